//! One module per subcommand.

pub mod info;
pub mod refraction;
pub mod synth;
pub mod rectify;
