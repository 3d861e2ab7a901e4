//! `uw-capture`: frame pairs in and results out (images, MCAP with Foxglove schemas).
//!
//! # Room
//!
//! Above the pipeline: it turns recordings, folders and pushed frames into the pipeline's
//! `StereoInput`s and writes reconstructions out. The server in `uw-recon` and the batch tools
//! use it; nothing below it imports it. (Issue 11 fills it in.)
