//! One module per subcommand.

pub mod calibrate;
pub mod demo;
pub mod detect;
pub mod bench;
pub mod info;
pub mod rig;
pub mod refraction;
pub mod synth;
pub mod rectify;
