// Row-tile geometry, the first member of every kernel's `Params` (see shaders/README.md).
struct Tile {
    in_w: u32,
    in_h: u32,      // full input height (borders are checked against it)
    in_y0: u32,     // first input row held in the bound input buffer(s)
    in_rows: u32,   // rows held
    out_w: u32,
    out_h: u32,     // full output height
    out_y0: u32,    // first output row of this tile
    out_rows: u32,  // rows of this tile (the bound output buffer holds exactly these)
}

// Index of (c, global row y, x) in a band buffer of `rows` rows starting at `y0`.
fn band_index(c: u32, y: u32, x: u32, y0: u32, rows: u32, w: u32) -> u32 {
    return (c * rows + (y - y0)) * w + x;
}

// +inf: the cost of volume entries without a match, and the disparity of pixels without any
// (WGSL has no infinite literal).
fn pos_inf() -> f32 {
    return bitcast<f32>(0x7f800000u);
}
