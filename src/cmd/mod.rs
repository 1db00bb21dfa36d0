//! One module per `vobench` subcommand.

pub mod bench;
pub mod check;
pub mod new;
pub mod render;
pub mod run;
pub mod suite;
pub mod sweep;
pub mod vo;
