//! `vobench vo`.
