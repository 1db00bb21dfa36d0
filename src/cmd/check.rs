//! `vobench check`.
