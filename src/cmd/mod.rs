//! One module per `vobench` subcommand.

pub mod check;
pub mod render;
pub mod run;
pub mod vo;
