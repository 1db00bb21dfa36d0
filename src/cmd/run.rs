//! `vobench run`.
