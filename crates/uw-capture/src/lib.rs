//! `uw-capture`: frame pairs in and results out (images, MCAP with Foxglove schemas).
