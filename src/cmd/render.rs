//! `vobench render`.
