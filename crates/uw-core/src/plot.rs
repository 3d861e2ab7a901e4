//! Minimal PNG line, scatter and bar plots for reports and analyses, with no plotting
//! dependency, and the drawing pieces they are made of (text, rectangles, thick lines) for the
//! pictures that [`crate::render`] composes.
//!
//! Draws onto an [`image::RgbImage`]: a white figure, a framed plot area with a light grid, numeric
//! tick labels at "nice" steps (1, 2, 5 × 10ᵏ), axis labels (the y label rotated), a title, any
//! number of series drawn as lines, markers and/or bars (optionally with error bars) in distinct
//! colours, and a legend in the top right corner of the plot area. Text uses an embedded 5×7
//! bitmap font (printable ASCII; other characters draw as `?`) scaled by an integer factor chosen
//! from the figure size.
//!
//! It lives in `uw-core` (not in the binary) so that the write stage (`uw_pipeline::write_outputs`)
//! and the scoring pictures of `uw-eval` can draw with the same font and axes as `uw-recon`'s
//! reports.
//!
//! ```no_run
//! use uw_core::plot::{LinePlot, SeriesStyle};
//! let xs = [0.5, 1.0, 1.5, 2.0];
//! let err_mm = [0.4, 1.1, 2.3, 4.0];
//! LinePlot::new("Depth error of the pinhole approximation")
//!     .x_label("depth (m)")
//!     .y_label("error (mm)")
//!     .series("calibrated at 0.6 m", &xs, &err_mm, SeriesStyle::line_markers())
//!     .save_png("error.png")?;
//! # Ok::<(), uw_core::Error>(())
//! ```
//!
//! All checks happen when rendering: a plot without series, an empty series, `xs`/`ys` of
//! different lengths or a non-finite value give [`Error::InvalidParameter`] naming the series.

use crate::error::{Error, Result};
use image::{Rgb, RgbImage};
use std::path::Path;

/// Colours given to series in order when their style names none (a colour-blind-safe palette,
/// Okabe & Ito 2008, without its yellow, which is hard to see on white).
pub const PALETTE: [Rgb<u8>; 7] = [
    Rgb([0, 114, 178]),   // blue
    Rgb([213, 94, 0]),    // vermillion
    Rgb([0, 158, 115]),   // bluish green
    Rgb([204, 121, 167]), // reddish purple
    Rgb([86, 180, 233]),  // sky blue
    Rgb([230, 159, 0]),   // orange
    Rgb([0, 0, 0]),       // black
];

/// The figures' background.
pub const WHITE: Rgb<u8> = Rgb([255, 255, 255]);
/// The colour of text.
pub const TEXT: Rgb<u8> = Rgb([20, 20, 20]);
const FRAME: Rgb<u8> = Rgb([60, 60, 60]);
const GRID: Rgb<u8> = Rgb([225, 225, 225]);

/// Marker shape of a series.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Marker {
    /// Filled disc.
    Circle,
    /// Filled square.
    Square,
    /// Diagonal cross.
    Cross,
}

/// How a series is drawn.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SeriesStyle {
    /// Connect consecutive points with straight segments.
    pub line: bool,
    /// Draw a marker at every point.
    pub marker: Option<Marker>,
    /// Colour; `None` takes the next colour of [`PALETTE`] (by series index).
    pub color: Option<Rgb<u8>>,
    /// Draw every point as a bar from 0 (or the bottom of the y range, if above 0) to its
    /// value, this wide in x units and centred on its x (grouped bars: offset the xs of each
    /// series within a category; histograms: the bin width).
    pub bar_width: Option<f64>,
}

impl SeriesStyle {
    /// Line only.
    pub fn line() -> Self {
        SeriesStyle { line: true, marker: None, color: None, bar_width: None }
    }

    /// Bars `width` x units wide, centred on each x.
    pub fn bars(width: f64) -> Self {
        SeriesStyle { line: false, marker: None, color: None, bar_width: Some(width) }
    }

    /// Markers only (scatter plot), discs.
    pub fn markers() -> Self {
        SeriesStyle { line: false, marker: Some(Marker::Circle), color: None, bar_width: None }
    }

    /// Line with disc markers.
    pub fn line_markers() -> Self {
        SeriesStyle { line: true, marker: Some(Marker::Circle), color: None, bar_width: None }
    }

    /// The same style with another marker shape.
    pub fn marker(mut self, m: Marker) -> Self {
        self.marker = Some(m);
        self
    }

    /// The same style with a fixed colour.
    pub fn color(mut self, c: Rgb<u8>) -> Self {
        self.color = Some(c);
        self
    }
}

#[derive(Debug, Clone)]
struct Series {
    name: String,
    xs: Vec<f64>,
    ys: Vec<f64>,
    /// Half-lengths of error bars (`y ± e`), one per point.
    errors: Option<Vec<f64>>,
    style: SeriesStyle,
}

/// A line/scatter plot, built step by step and rendered with [`LinePlot::render`] or
/// [`LinePlot::save_png`].
#[derive(Debug, Clone)]
pub struct LinePlot {
    title: String,
    x_label: String,
    y_label: String,
    width: u32,
    height: u32,
    x_range: Option<(f64, f64)>,
    y_range: Option<(f64, f64)>,
    legend: bool,
    series: Vec<Series>,
    x_categories: Option<Vec<String>>,
}

/// Where the data lands in the image: the plot area in pixels and the axis ranges mapped onto it.
/// Lets callers (and tests) find the pixel of a data point.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PlotFrame {
    /// Left edge of the plot area (pixel column of `x_min`).
    pub left: f64,
    /// Right edge of the plot area (pixel column of `x_max`).
    pub right: f64,
    /// Top edge of the plot area (pixel row of `y_max`).
    pub top: f64,
    /// Bottom edge of the plot area (pixel row of `y_min`).
    pub bottom: f64,
    /// Axis range along x, `(min, max)`.
    pub x_range: (f64, f64),
    /// Axis range along y, `(min, max)`.
    pub y_range: (f64, f64),
}

impl PlotFrame {
    /// The pixel `(column, row)` at which the data point `(x, y)` is drawn.
    pub fn to_pixel(self, x: f64, y: f64) -> (f64, f64) {
        let u = self.left
            + (x - self.x_range.0) / (self.x_range.1 - self.x_range.0) * (self.right - self.left);
        let v = self.bottom
            - (y - self.y_range.0) / (self.y_range.1 - self.y_range.0) * (self.bottom - self.top);
        (u, v)
    }
}

impl LinePlot {
    /// An empty 800×600 plot with a title.
    pub fn new(title: impl Into<String>) -> Self {
        LinePlot {
            title: title.into(),
            x_label: String::new(),
            y_label: String::new(),
            width: 800,
            height: 600,
            x_range: None,
            y_range: None,
            legend: true,
            series: Vec::new(),
            x_categories: None,
        }
    }

    /// Figure size in pixels (at least 200×150).
    pub fn size(mut self, width: u32, height: u32) -> Self {
        self.width = width;
        self.height = height;
        self
    }

    /// Label under the x axis.
    pub fn x_label(mut self, label: impl Into<String>) -> Self {
        self.x_label = label.into();
        self
    }

    /// Label left of the y axis (drawn rotated).
    pub fn y_label(mut self, label: impl Into<String>) -> Self {
        self.y_label = label.into();
        self
    }

    /// Fixes the x axis range instead of fitting it to the data; points outside are clipped.
    pub fn x_range(mut self, min: f64, max: f64) -> Self {
        self.x_range = Some((min, max));
        self
    }

    /// Fixes the y axis range instead of fitting it to the data; points outside are clipped.
    pub fn y_range(mut self, min: f64, max: f64) -> Self {
        self.y_range = Some((min, max));
        self
    }

    /// Makes the x axis categorical: category `i` sits at `x = i` (ticks labelled with the
    /// names, axis from `-0.5` to `n - 0.5`), for values per condition rather than per number.
    pub fn x_categories<S: AsRef<str>>(mut self, names: &[S]) -> Self {
        self.x_categories = Some(names.iter().map(|n| n.as_ref().to_string()).collect());
        self
    }

    /// Shows or hides the legend (shown by default; it lists the series that have a name).
    pub fn legend(mut self, show: bool) -> Self {
        self.legend = show;
        self
    }

    /// Adds a series; `xs` and `ys` must have the same, non-zero length (checked when rendering).
    pub fn series(
        mut self,
        name: impl Into<String>,
        xs: &[f64],
        ys: &[f64],
        style: SeriesStyle,
    ) -> Self {
        self.series.push(Series {
            name: name.into(),
            xs: xs.to_vec(),
            ys: ys.to_vec(),
            errors: None,
            style,
        });
        self
    }

    /// Adds a series with an error bar at every point, from `y − e` to `y + e` (`errors` are
    /// half-lengths >= 0, one per point; checked when rendering), e.g. the standard deviation
    /// over the cases a mean is taken over.
    pub fn series_with_errors(
        mut self,
        name: impl Into<String>,
        xs: &[f64],
        ys: &[f64],
        errors: &[f64],
        style: SeriesStyle,
    ) -> Self {
        self.series.push(Series {
            name: name.into(),
            xs: xs.to_vec(),
            ys: ys.to_vec(),
            errors: Some(errors.to_vec()),
            style,
        });
        self
    }

    /// The colour series `index` is drawn in.
    pub fn series_color(&self, index: usize) -> Option<Rgb<u8>> {
        self.series.get(index).map(|s| s.style.color.unwrap_or(PALETTE[index % PALETTE.len()]))
    }

    fn validate(&self) -> Result<()> {
        if self.width < 200 || self.height < 150 || self.width > 16_384 || self.height > 16_384 {
            return Err(Error::invalid(
                "plot size",
                format!(
                    "{}x{} must be within 200x150 ..= 16384x16384 pixels",
                    self.width, self.height
                ),
            ));
        }
        if self.series.is_empty() {
            return Err(Error::invalid(
                "plot series",
                format!("plot {:?} has no series; add one with .series()", self.title),
            ));
        }
        for (i, s) in self.series.iter().enumerate() {
            let name = format!("series[{i}] {:?}", s.name);
            if s.xs.len() != s.ys.len() {
                return Err(Error::invalid(
                    name,
                    format!("xs has {} values but ys has {}", s.xs.len(), s.ys.len()),
                ));
            }
            if s.xs.is_empty() {
                return Err(Error::invalid(name, "has no points"));
            }
            if let Some(k) =
                s.xs.iter().zip(&s.ys).position(|(x, y)| !x.is_finite() || !y.is_finite())
            {
                return Err(Error::invalid(
                    name,
                    format!(
                        "point {k} is ({}, {}); values must be finite (drop NaN/inf points first)",
                        s.xs[k], s.ys[k]
                    ),
                ));
            }
            if !s.style.line && s.style.marker.is_none() && s.style.bar_width.is_none() {
                return Err(Error::invalid(name, "style draws neither a line, markers nor bars"));
            }
            if let Some(w) = s.style.bar_width
                && !(w.is_finite() && w > 0.0)
            {
                return Err(Error::invalid(
                    name,
                    format!("bar width {w} must be finite and > 0 (x units)"),
                ));
            }
            if let Some(e) = &s.errors {
                if e.len() != s.xs.len() {
                    return Err(Error::invalid(
                        name,
                        format!("{} error bars for {} points", e.len(), s.xs.len()),
                    ));
                }
                if let Some(k) = e.iter().position(|e| !(e.is_finite() && *e >= 0.0)) {
                    return Err(Error::invalid(
                        name,
                        format!("error bar {k} is {}; half-lengths must be finite and >= 0", e[k]),
                    ));
                }
            }
        }
        if self.x_categories.as_ref().is_some_and(|c| c.is_empty()) {
            return Err(Error::invalid("x_categories", "needs at least one category name"));
        }
        for (axis, r) in [("x_range", self.x_range), ("y_range", self.y_range)] {
            if let Some((lo, hi)) = r
                && !(lo.is_finite() && hi.is_finite() && lo < hi)
            {
                return Err(Error::invalid(
                    axis,
                    format!("({lo}, {hi}) must be finite with min < max"),
                ));
            }
        }
        Ok(())
    }

    fn text_scale(&self) -> u32 {
        (self.width.min(self.height * 4 / 3) / 400).max(1)
    }

    fn ticks(&self) -> (Ticks, Ticks) {
        // The data's extent: bars reach their half-width along x and 0 along y, error bars
        // their ends.
        let (mut x_lo, mut x_hi) = (f64::INFINITY, f64::NEG_INFINITY);
        let (mut y_lo, mut y_hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for s in &self.series {
            let half = s.style.bar_width.map_or(0.0, |w| w / 2.0);
            for (k, (x, y)) in s.xs.iter().zip(&s.ys).enumerate() {
                let e = s.errors.as_ref().map_or(0.0, |e| e[k]);
                x_lo = x_lo.min(x - half);
                x_hi = x_hi.max(x + half);
                y_lo = y_lo.min(y - e);
                y_hi = y_hi.max(y + e);
                if s.style.bar_width.is_some() {
                    y_lo = y_lo.min(0.0);
                    y_hi = y_hi.max(0.0);
                }
            }
        }
        let xt = match &self.x_categories {
            Some(c) => Ticks { min: -0.5, max: c.len() as f64 - 0.5, step: 1.0 },
            None => Ticks::new(self.x_range.unwrap_or((x_lo, x_hi)), self.x_range.is_some(), 8),
        };
        let yt = Ticks::new(self.y_range.unwrap_or((y_lo, y_hi)), self.y_range.is_some(), 7);
        (xt, yt)
    }

    /// The plot area and axis ranges the rendered image uses.
    pub fn frame(&self) -> Result<PlotFrame> {
        self.validate()?;
        let (xt, yt) = self.ticks();
        Ok(self.frame_for(&xt, &yt))
    }

    fn frame_for(&self, xt: &Ticks, yt: &Ticks) -> PlotFrame {
        let s = self.text_scale() as f64;
        let (cw, ch) = (6.0 * s, 9.0 * s);
        let y_tick_chars = yt.labels().iter().map(|l| l.chars().count()).max().unwrap_or(1) as f64;
        let left = (if self.y_label.is_empty() { 0.0 } else { ch + 4.0 * s })
            + y_tick_chars * cw
            + 12.0 * s;
        let top = if self.title.is_empty() { 8.0 * s } else { 2.0 * ch + 8.0 * s };
        let bottom_margin = ch + 8.0 * s + if self.x_label.is_empty() { 0.0 } else { ch + 4.0 * s };
        let right_margin = 3.0 * cw;
        PlotFrame {
            left: left.round(),
            right: (self.width as f64 - right_margin).round(),
            top: top.round(),
            bottom: (self.height as f64 - bottom_margin).round(),
            x_range: (xt.min, xt.max),
            y_range: (yt.min, yt.max),
        }
    }

    /// Draws the plot.
    pub fn render(&self) -> Result<RgbImage> {
        self.validate()?;
        let (xt, yt) = self.ticks();
        let f = self.frame_for(&xt, &yt);
        let s = self.text_scale();
        let (w, h) = (self.width, self.height);
        let mut img = RgbImage::from_pixel(w, h, WHITE);
        let (l, r, t, b) = (f.left as i64, f.right as i64, f.top as i64, f.bottom as i64);
        let clip = Clip { x0: l, y0: t, x1: r, y1: b };
        let full = Clip { x0: 0, y0: 0, x1: w as i64 - 1, y1: h as i64 - 1 };

        // Grid, then frame and ticks.
        let tick_len = 4 * s as i64;
        let x_ticks: Vec<(f64, String)> = match &self.x_categories {
            Some(c) => c.iter().enumerate().map(|(i, n)| (i as f64, n.clone())).collect(),
            None => xt.values().into_iter().zip(xt.labels()).collect(),
        };
        for (v, label) in &x_ticks {
            let u = f.to_pixel(*v, f.y_range.0).0.round() as i64;
            fill_rect(&mut img, &clip, u, t, u, b, GRID);
            fill_rect(&mut img, &full, u, b, u, b + tick_len, FRAME);
            let tw = text_width(label, s) as i64;
            draw_text(&mut img, &full, u - tw / 2, b + tick_len + 3 * s as i64, label, s, TEXT);
        }
        for (v, label) in yt.values().iter().zip(yt.labels()) {
            let y = f.to_pixel(f.x_range.0, *v).1.round() as i64;
            fill_rect(&mut img, &clip, l, y, r, y, GRID);
            fill_rect(&mut img, &full, l - tick_len, y, l, y, FRAME);
            let tw = text_width(&label, s) as i64;
            draw_text(
                &mut img,
                &full,
                l - tick_len - 3 * s as i64 - tw,
                y - 3 * s as i64,
                &label,
                s,
                TEXT,
            );
        }
        for (x0, y0, x1, y1) in [(l, t, r, t), (l, b, r, b), (l, t, l, b), (r, t, r, b)] {
            fill_rect(&mut img, &full, x0, y0, x1, y1, FRAME);
        }

        // Series.
        let lw = s as f64 * 1.0 + 0.5; // line half-width in pixels
        let mr = 3.0 * s as f64 + 0.5; // marker radius
        // Bars first, so lines and markers of other series stay visible over them.
        let base_y = f.y_range.0.max(0.0).min(f.y_range.1);
        for (i, ser) in self.series.iter().enumerate() {
            let Some(bw) = ser.style.bar_width else { continue };
            let col = self.series_color(i).expect("index in range");
            for (x, y) in ser.xs.iter().zip(&ser.ys) {
                let (u0, v0) = f.to_pixel(x - bw / 2.0, base_y);
                let (u1, v1) = f.to_pixel(x + bw / 2.0, *y);
                // Neighbouring bars of width w meet without overlapping: [u0, u1) in pixels.
                let (a, b) = (u0.round() as i64, (u1.round() as i64 - 1).max(u0.round() as i64));
                fill_rect(&mut img, &clip, a, v0.round() as i64, b, v1.round() as i64, col);
            }
        }
        for (i, ser) in self.series.iter().enumerate() {
            let col = self.series_color(i).expect("index in range");
            let pts: Vec<(f64, f64)> =
                ser.xs.iter().zip(&ser.ys).map(|(x, y)| f.to_pixel(*x, *y)).collect();
            if let Some(errs) = &ser.errors {
                // Whiskers in the frame colour (visible over a bar of any colour), with caps a
                // third of the bar wide (or of 8 marker radii without bars).
                let cap = ser.style.bar_width.map_or(8.0 * mr, |w| {
                    (f.to_pixel(w, 0.0).0 - f.to_pixel(0.0, 0.0).0).abs() / 3.0
                });
                let wl = (lw * 0.6).max(0.6);
                for ((x, y), e) in ser.xs.iter().zip(&ser.ys).zip(errs) {
                    let (u, lo) = f.to_pixel(*x, y - e);
                    let hi = f.to_pixel(*x, y + e).1;
                    draw_segment(&mut img, &clip, (u, lo), (u, hi), wl, FRAME);
                    for v in [lo, hi] {
                        draw_segment(
                            &mut img,
                            &clip,
                            (u - cap / 2.0, v),
                            (u + cap / 2.0, v),
                            wl,
                            FRAME,
                        );
                    }
                }
            }
            if ser.style.line {
                for p in pts.windows(2) {
                    draw_segment(&mut img, &clip, p[0], p[1], lw, col);
                }
                if pts.len() == 1 && ser.style.marker.is_none() {
                    draw_disc(&mut img, &clip, pts[0], lw, col);
                }
            }
            if let Some(m) = ser.style.marker {
                for p in &pts {
                    draw_marker(&mut img, &clip, *p, mr, m, col);
                }
            }
        }

        // Legend: white box in the top-right corner of the plot area.
        // Series without a name (e.g. the bins of a histogram coloured one by one) are left out.
        let named: Vec<(usize, &Series)> =
            self.series.iter().enumerate().filter(|(_, s)| !s.name.is_empty()).collect();
        if self.legend && !named.is_empty() {
            let cw = 6 * s as i64;
            let row_h = 11 * s as i64;
            let sample = 4 * cw;
            let name_w =
                named.iter().map(|(_, ser)| text_width(&ser.name, s) as i64).max().unwrap_or(0);
            let bw = sample + name_w + 2 * cw;
            let bh = row_h * named.len() as i64 + row_h / 2;
            let (bx1, by0) = (r - cw, t + cw);
            let bx0 = (bx1 - bw).max(l + 2);
            fill_rect(&mut img, &clip, bx0, by0, bx1, by0 + bh, WHITE);
            for (x0, y0, x1, y1) in [
                (bx0, by0, bx1, by0),
                (bx0, by0 + bh, bx1, by0 + bh),
                (bx0, by0, bx0, by0 + bh),
                (bx1, by0, bx1, by0 + bh),
            ] {
                fill_rect(&mut img, &clip, x0, y0, x1, y1, FRAME);
            }
            for (row, &(i, ser)) in named.iter().enumerate() {
                let col = self.series_color(i).expect("index in range");
                let cy = by0 + row_h / 3 + row_h * row as i64 + 3 * s as i64 + s as i64 / 2;
                let (sx0, sx1) = ((bx0 + cw) as f64, (bx0 + cw + sample - cw) as f64);
                if ser.style.bar_width.is_some() {
                    let hh = 3 * s as i64;
                    fill_rect(&mut img, &clip, sx0 as i64, cy - hh, sx1 as i64, cy + hh, col);
                }
                if ser.style.line {
                    draw_segment(&mut img, &clip, (sx0, cy as f64), (sx1, cy as f64), lw, col);
                }
                if let Some(m) = ser.style.marker {
                    draw_marker(&mut img, &clip, ((sx0 + sx1) / 2.0, cy as f64), mr, m, col);
                }
                draw_text(
                    &mut img,
                    &clip,
                    bx0 + cw + sample,
                    cy - 3 * s as i64,
                    &ser.name,
                    s,
                    TEXT,
                );
            }
        }

        // Title, axis labels.
        if !self.title.is_empty() {
            let ts = s + 1;
            let tw = text_width(&self.title, ts) as i64;
            let x = ((l + r) / 2 - tw / 2).max(2);
            draw_text(&mut img, &full, x, (4 * s) as i64, &self.title, ts, TEXT);
        }
        if !self.x_label.is_empty() {
            let tw = text_width(&self.x_label, s) as i64;
            let y = h as i64 - 4 * s as i64 - 7 * s as i64;
            draw_text(&mut img, &full, (l + r) / 2 - tw / 2, y, &self.x_label, s, TEXT);
        }
        if !self.y_label.is_empty() {
            let tw = text_width(&self.y_label, s) as i64;
            draw_text_vertical(
                &mut img,
                &full,
                4 * s as i64,
                (t + b) / 2 + tw / 2,
                &self.y_label,
                s,
                TEXT,
            );
        }
        Ok(img)
    }

    /// Renders and writes the plot as PNG.
    pub fn save_png(&self, path: impl AsRef<Path>) -> Result<()> {
        let path = path.as_ref();
        let img = self.render()?;
        img.save_with_format(path, image::ImageFormat::Png)
            .map_err(|source| Error::Image { path: path.into(), source })
    }
}

/// Tick positions along one axis: `min`/`max` are the axis ends; ticks at multiples of `step`.
#[derive(Debug, Clone, Copy)]
struct Ticks {
    min: f64,
    max: f64,
    step: f64,
}

impl Ticks {
    /// Ticks for data in `[lo, hi]`; when `fixed`, the axis ends stay at `lo`/`hi`, otherwise they
    /// are widened to the enclosing ticks.
    fn new((mut lo, mut hi): (f64, f64), fixed: bool, target: usize) -> Self {
        if hi - lo <= f64::EPSILON * hi.abs().max(lo.abs()).max(1e-300) * 4.0 {
            // A single value (or a flat series): give it room so the axis is not degenerate.
            let pad = if lo == 0.0 { 1.0 } else { 0.1 * lo.abs() };
            lo -= pad;
            hi += pad;
        }
        let step = nice_step((hi - lo) / target as f64);
        if fixed {
            Ticks { min: lo, max: hi, step }
        } else {
            Ticks { min: (lo / step).floor() * step, max: (hi / step).ceil() * step, step }
        }
    }

    fn values(&self) -> Vec<f64> {
        let k0 = (self.min / self.step - 1e-9).ceil() as i64;
        let k1 = (self.max / self.step + 1e-9).floor() as i64;
        (k0..=k1).map(|k| k as f64 * self.step).collect()
    }

    fn labels(&self) -> Vec<String> {
        let vals = self.values();
        let big = vals.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        let exp_form = big >= 1e6 || self.step < 1e-4;
        let decimals = (-self.step.log10().floor()).max(0.0) as usize;
        vals.iter()
            .map(|&v| {
                let v = if v.abs() < self.step * 1e-6 { 0.0 } else { v };
                if exp_form { format!("{v:.2e}") } else { format!("{v:.decimals$}") }
            })
            .collect()
    }
}

/// The smallest 1, 2 or 5 × 10ᵏ at least `raw`.
fn nice_step(raw: f64) -> f64 {
    let p = 10f64.powf(raw.log10().floor());
    let m = raw / p;
    let k = if m <= 1.0 {
        1.0
    } else if m <= 2.0 {
        2.0
    } else if m <= 5.0 {
        5.0
    } else {
        10.0
    };
    k * p
}

/// Inclusive pixel rectangle drawing is allowed in.
#[derive(Debug, Clone, Copy)]
struct Clip {
    x0: i64,
    y0: i64,
    x1: i64,
    y1: i64,
}

fn put(img: &mut RgbImage, c: &Clip, x: i64, y: i64, col: Rgb<u8>) {
    if x >= c.x0
        && x <= c.x1
        && y >= c.y0
        && y <= c.y1
        && x >= 0
        && y >= 0
        && (x as u32) < img.width()
        && (y as u32) < img.height()
    {
        img.put_pixel(x as u32, y as u32, col);
    }
}

fn fill_rect(img: &mut RgbImage, c: &Clip, x0: i64, y0: i64, x1: i64, y1: i64, col: Rgb<u8>) {
    for y in y0.min(y1)..=y0.max(y1) {
        for x in x0.min(x1)..=x0.max(x1) {
            put(img, c, x, y, col);
        }
    }
}

/// Pixels within `radius` of the segment `a`–`b` (a thick line with round caps).
fn draw_segment(
    img: &mut RgbImage,
    c: &Clip,
    a: (f64, f64),
    b: (f64, f64),
    radius: f64,
    col: Rgb<u8>,
) {
    let (xmin, xmax) = (a.0.min(b.0) - radius, a.0.max(b.0) + radius);
    let (ymin, ymax) = (a.1.min(b.1) - radius, a.1.max(b.1) + radius);
    // Segments far outside the image (a fixed range that clips data) are skipped cheaply.
    let (xmin, xmax) = (xmin.max(c.x0 as f64 - 1.0), xmax.min(c.x1 as f64 + 1.0));
    let (ymin, ymax) = (ymin.max(c.y0 as f64 - 1.0), ymax.min(c.y1 as f64 + 1.0));
    if xmin > xmax || ymin > ymax {
        return;
    }
    let (dx, dy) = (b.0 - a.0, b.1 - a.1);
    let len2 = dx * dx + dy * dy;
    let r2 = radius * radius;
    for y in ymin.floor() as i64..=ymax.ceil() as i64 {
        for x in xmin.floor() as i64..=xmax.ceil() as i64 {
            let (px, py) = (x as f64 - a.0, y as f64 - a.1);
            let t = if len2 > 0.0 { ((px * dx + py * dy) / len2).clamp(0.0, 1.0) } else { 0.0 };
            let (ex, ey) = (px - t * dx, py - t * dy);
            if ex * ex + ey * ey <= r2 {
                put(img, c, x, y, col);
            }
        }
    }
}

fn draw_disc(img: &mut RgbImage, c: &Clip, p: (f64, f64), radius: f64, col: Rgb<u8>) {
    draw_segment(img, c, p, p, radius, col);
}

fn draw_marker(img: &mut RgbImage, c: &Clip, p: (f64, f64), r: f64, m: Marker, col: Rgb<u8>) {
    match m {
        Marker::Circle => draw_disc(img, c, p, r, col),
        Marker::Square => {
            let h = r * 0.85;
            fill_rect(
                img,
                c,
                (p.0 - h).round() as i64,
                (p.1 - h).round() as i64,
                (p.0 + h).round() as i64,
                (p.1 + h).round() as i64,
                col,
            )
        }
        Marker::Cross => {
            let w = (r / 3.0).max(0.8);
            draw_segment(img, c, (p.0 - r, p.1 - r), (p.0 + r, p.1 + r), w, col);
            draw_segment(img, c, (p.0 - r, p.1 + r), (p.0 + r, p.1 - r), w, col);
        }
    }
}

/// Draws a label (the plots' font at scale `s`) with its top-left corner at `(x, y)` anywhere
/// on `img`.
pub fn label(img: &mut RgbImage, x: i64, y: i64, text: &str, s: u32, col: Rgb<u8>) {
    let c = Clip { x0: 0, y0: 0, x1: img.width() as i64 - 1, y1: img.height() as i64 - 1 };
    draw_text(img, &c, x, y, text, s, col);
}

/// Draws a label rotated 90° counter-clockwise (reading bottom to top) whose first glyph has
/// its bottom-left corner at `(x, y)`.
pub fn label_vertical(img: &mut RgbImage, x: i64, y: i64, text: &str, s: u32, col: Rgb<u8>) {
    let c = Clip { x0: 0, y0: 0, x1: img.width() as i64 - 1, y1: img.height() as i64 - 1 };
    draw_text_vertical(img, &c, x, y, text, s, col);
}

/// Width in pixels of a [`label`] at scale `s` (the height is `7 * s`).
pub fn label_width(text: &str, s: u32) -> u32 {
    text_width(text, s)
}

/// Fills the rectangle between the corners `(x0, y0)` and `(x1, y1)` (inclusive), clipped to
/// the image.
pub fn rect(img: &mut RgbImage, x0: i64, y0: i64, x1: i64, y1: i64, col: Rgb<u8>) {
    let c = Clip { x0: 0, y0: 0, x1: img.width() as i64 - 1, y1: img.height() as i64 - 1 };
    fill_rect(img, &c, x0, y0, x1, y1, col);
}

/// Draws the pixels within `radius` of the segment `a`–`b` (a thick line with round caps),
/// clipped to the image.
pub fn segment(img: &mut RgbImage, a: (f64, f64), b: (f64, f64), radius: f64, col: Rgb<u8>) {
    let c = Clip { x0: 0, y0: 0, x1: img.width() as i64 - 1, y1: img.height() as i64 - 1 };
    draw_segment(img, &c, a, b, radius, col);
}

/// Width in pixels of `text` at scale `s` (6 columns per character: 5 of glyph, 1 of space).
fn text_width(text: &str, s: u32) -> u32 {
    (text.chars().count() as u32 * 6).saturating_sub(1) * s
}

/// Draws `text` with its top-left corner at `(x, y)`.
fn draw_text(img: &mut RgbImage, c: &Clip, x: i64, y: i64, text: &str, s: u32, col: Rgb<u8>) {
    let s = s as i64;
    for (i, ch) in text.chars().enumerate() {
        let g = glyph(ch);
        let gx = x + i as i64 * 6 * s;
        for (row, bits) in g.iter().enumerate() {
            for colm in 0..5 {
                if bits & (0x10 >> colm) != 0 {
                    fill_rect(
                        img,
                        c,
                        gx + colm * s,
                        y + row as i64 * s,
                        gx + colm * s + s - 1,
                        y + row as i64 * s + s - 1,
                        col,
                    );
                }
            }
        }
    }
}

/// Draws `text` rotated 90° counter-clockwise (reading bottom to top), starting at `(x, y)`,
/// which is the bottom-left corner of the first glyph.
fn draw_text_vertical(
    img: &mut RgbImage,
    c: &Clip,
    x: i64,
    y: i64,
    text: &str,
    s: u32,
    col: Rgb<u8>,
) {
    let s = s as i64;
    for (i, ch) in text.chars().enumerate() {
        let g = glyph(ch);
        let gy = y - i as i64 * 6 * s;
        for (row, bits) in g.iter().enumerate() {
            for colm in 0..5 {
                if bits & (0x10 >> colm) != 0 {
                    // Glyph (colm, row) -> image (x + row, y - colm).
                    let px = x + row as i64 * s;
                    let py = gy - colm * s;
                    fill_rect(img, c, px, py - s + 1, px + s - 1, py, col);
                }
            }
        }
    }
}

/// The 5×7 glyph of `ch`: seven rows, top first, bit 4 the leftmost column.
fn glyph(ch: char) -> &'static [u8; 7] {
    let code = ch as u32;
    let idx = if (32..=126).contains(&code) { code - 32 } else { b'?' as u32 - 32 };
    &FONT[idx as usize]
}

/// Parses one glyph picture: seven rows of five `#`/`.` separated by single spaces.
const fn parse_glyph(pic: &str) -> [u8; 7] {
    let b = pic.as_bytes();
    assert!(b.len() == 7 * 6 - 1, "glyph picture must be 7 rows of 5");
    let mut rows = [0u8; 7];
    let mut r = 0;
    while r < 7 {
        let mut c = 0;
        while c < 5 {
            let v = b[r * 6 + c];
            assert!(v == b'#' || v == b'.', "glyph pictures use '#' and '.'");
            if v == b'#' {
                rows[r] |= 0x10 >> c;
            }
            c += 1;
        }
        r += 1;
    }
    rows
}

const fn parse_font(pics: [&str; 95]) -> [[u8; 7]; 95] {
    let mut out = [[0u8; 7]; 95];
    let mut i = 0;
    while i < 95 {
        out[i] = parse_glyph(pics[i]);
        i += 1;
    }
    out
}

/// Printable ASCII (32 ..= 126) as 5×7 pictures, drawn for this crate.
const FONT: [[u8; 7]; 95] = parse_font([
    "..... ..... ..... ..... ..... ..... .....", // ' '
    "..#.. ..#.. ..#.. ..#.. ..#.. ..... ..#..", // !
    ".#.#. .#.#. ..... ..... ..... ..... .....", // "
    ".#.#. ##### .#.#. .#.#. .#.#. ##### .#.#.", // #
    "..#.. .#### #.#.. .###. ..#.# ####. ..#..", // $
    "##... ##..# ...#. ..#.. .#... #..## ...##", // %
    ".##.. #..#. #.#.. .#... #.#.# #..#. .##.#", // &
    "..#.. ..#.. ..... ..... ..... ..... .....", // '
    "...#. ..#.. .#... .#... .#... ..#.. ...#.", // (
    ".#... ..#.. ...#. ...#. ...#. ..#.. .#...", // )
    "..... ..#.. #.#.# .###. #.#.# ..#.. .....", // *
    "..... ..#.. ..#.. ##### ..#.. ..#.. .....", // +
    "..... ..... ..... ..... .##.. ..#.. .#...", // ,
    "..... ..... ..... ##### ..... ..... .....", // -
    "..... ..... ..... ..... ..... .##.. .##..", // .
    "..... ....# ...#. ..#.. .#... #.... .....", // /
    ".###. #...# #..## #.#.# ##..# #...# .###.", // 0
    "..#.. .##.. ..#.. ..#.. ..#.. ..#.. .###.", // 1
    ".###. #...# ....# ...#. ..#.. .#... #####", // 2
    "##### ...#. ..#.. ...#. ....# #...# .###.", // 3
    "...#. ..##. .#.#. #..#. ##### ...#. ...#.", // 4
    "##### #.... ####. ....# ....# #...# .###.", // 5
    "..##. .#... #.... ####. #...# #...# .###.", // 6
    "##### ....# ...#. ..#.. .#... .#... .#...", // 7
    ".###. #...# #...# .###. #...# #...# .###.", // 8
    ".###. #...# #...# .#### ....# ...#. .##..", // 9
    "..... .##.. .##.. ..... .##.. .##.. .....", // :
    "..... .##.. .##.. ..... .##.. ..#.. .#...", // ;
    "...#. ..#.. .#... #.... .#... ..#.. ...#.", // <
    "..... ..... ##### ..... ##### ..... .....", // =
    ".#... ..#.. ...#. ....# ...#. ..#.. .#...", // >
    ".###. #...# ....# ...#. ..#.. ..... ..#..", // ?
    ".###. #...# ....# .##.# #.#.# #.#.# .###.", // @
    ".###. #...# #...# ##### #...# #...# #...#", // A
    "####. #...# #...# ####. #...# #...# ####.", // B
    ".###. #...# #.... #.... #.... #...# .###.", // C
    "###.. #..#. #...# #...# #...# #..#. ###..", // D
    "##### #.... #.... ####. #.... #.... #####", // E
    "##### #.... #.... ####. #.... #.... #....", // F
    ".###. #...# #.... #.### #...# #...# .####", // G
    "#...# #...# #...# ##### #...# #...# #...#", // H
    ".###. ..#.. ..#.. ..#.. ..#.. ..#.. .###.", // I
    "..### ...#. ...#. ...#. ...#. #..#. .##..", // J
    "#...# #..#. #.#.. ##... #.#.. #..#. #...#", // K
    "#.... #.... #.... #.... #.... #.... #####", // L
    "#...# ##.## #.#.# #.#.# #...# #...# #...#", // M
    "#...# #...# ##..# #.#.# #..## #...# #...#", // N
    ".###. #...# #...# #...# #...# #...# .###.", // O
    "####. #...# #...# ####. #.... #.... #....", // P
    ".###. #...# #...# #...# #.#.# #..#. .##.#", // Q
    "####. #...# #...# ####. #.#.. #..#. #...#", // R
    ".#### #.... #.... .###. ....# ....# ####.", // S
    "##### ..#.. ..#.. ..#.. ..#.. ..#.. ..#..", // T
    "#...# #...# #...# #...# #...# #...# .###.", // U
    "#...# #...# #...# #...# #...# .#.#. ..#..", // V
    "#...# #...# #...# #.#.# #.#.# #.#.# .#.#.", // W
    "#...# #...# .#.#. ..#.. .#.#. #...# #...#", // X
    "#...# #...# .#.#. ..#.. ..#.. ..#.. ..#..", // Y
    "##### ....# ...#. ..#.. .#... #.... #####", // Z
    ".###. .#... .#... .#... .#... .#... .###.", // [
    "..... #.... .#... ..#.. ...#. ....# .....", // backslash
    ".###. ...#. ...#. ...#. ...#. ...#. .###.", // ]
    "..#.. .#.#. #...# ..... ..... ..... .....", // ^
    "..... ..... ..... ..... ..... ..... #####", // _
    ".#... ..#.. ..... ..... ..... ..... .....", // `
    "..... ..... .###. ....# .#### #...# .####", // a
    "#.... #.... #.##. ##..# #...# #...# ####.", // b
    "..... ..... .###. #.... #.... #...# .###.", // c
    "....# ....# .##.# #..## #...# #...# .####", // d
    "..... ..... .###. #...# ##### #.... .###.", // e
    "..##. .#..# .#... ###.. .#... .#... .#...", // f
    "..... .#### #...# #...# .#### ....# .###.", // g
    "#.... #.... #.##. ##..# #...# #...# #...#", // h
    "..#.. ..... .##.. ..#.. ..#.. ..#.. .###.", // i
    "...#. ..... ..##. ...#. ...#. #..#. .##..", // j
    "#.... #.... #..#. #.#.. ##... #.#.. #..#.", // k
    ".##.. ..#.. ..#.. ..#.. ..#.. ..#.. .###.", // l
    "..... ..... ##.#. #.#.# #.#.# #...# #...#", // m
    "..... ..... #.##. ##..# #...# #...# #...#", // n
    "..... ..... .###. #...# #...# #...# .###.", // o
    "..... ..... ####. #...# ####. #.... #....", // p
    "..... ..... .##.# #..## .#### ....# ....#", // q
    "..... ..... #.##. ##..# #.... #.... #....", // r
    "..... ..... .###. #.... .###. ....# ####.", // s
    ".#... .#... ###.. .#... .#... .#..# ..##.", // t
    "..... ..... #...# #...# #...# #..## .##.#", // u
    "..... ..... #...# #...# #...# .#.#. ..#..", // v
    "..... ..... #...# #...# #.#.# #.#.# .#.#.", // w
    "..... ..... #...# .#.#. ..#.. .#.#. #...#", // x
    "..... ..... #...# #...# .#### ....# .###.", // y
    "..... ..... ##### ...#. ..#.. .#... #####", // z
    "...#. ..#.. ..#.. .#... ..#.. ..#.. ...#.", // {
    "..#.. ..#.. ..#.. ..#.. ..#.. ..#.. ..#..", // |
    ".#... ..#.. ..#.. ...#. ..#.. ..#.. .#...", // }
    "..... ..... .#... #.#.# ...#. ..... .....", // ~
]);

#[cfg(test)]
mod tests {
    use super::*;

    fn count_color(img: &RgbImage, col: Rgb<u8>) -> usize {
        img.pixels().filter(|p| **p == col).count()
    }

    /// Whether a pixel of `col` lies within `r` pixels of `(u, v)`.
    fn color_near(img: &RgbImage, u: f64, v: f64, r: i64, col: Rgb<u8>) -> bool {
        let (u, v) = (u.round() as i64, v.round() as i64);
        (v - r..=v + r).any(|y| {
            (u - r..=u + r).any(|x| {
                x >= 0
                    && y >= 0
                    && (x as u32) < img.width()
                    && (y as u32) < img.height()
                    && *img.get_pixel(x as u32, y as u32) == col
            })
        })
    }

    #[test]
    fn series_colours_are_drawn_at_their_data_points() {
        // Property: each series' exact colour appears within 1 px of every data point's pixel
        // (markers of radius >= 3 px are drawn there), and nowhere is a colour of an absent series.
        let xs: Vec<f64> = (0..20).map(|i| i as f64 * 0.1).collect();
        let ys1: Vec<f64> = xs.iter().map(|x| x * x).collect();
        let ys2: Vec<f64> = xs.iter().map(|x| x * x + 1.5).collect(); // never overlaps ys1
        let plot = LinePlot::new("Two series")
            .x_label("x (m)")
            .y_label("y (mm)")
            .series("square", &xs, &ys1, SeriesStyle::line_markers())
            .series("shifted", &xs, &ys2, SeriesStyle::markers().marker(Marker::Square));
        let img = plot.render().unwrap();
        assert_eq!(img.dimensions(), (800, 600));
        let f = plot.frame().unwrap();
        for (i, ys) in [&ys1, &ys2].into_iter().enumerate() {
            let col = plot.series_color(i).unwrap();
            assert_eq!(col, PALETTE[i]);
            for (x, y) in xs.iter().zip(ys) {
                let (u, v) = f.to_pixel(*x, *y);
                assert!(
                    color_near(&img, u, v, 1, col),
                    "series {i} missing at ({x}, {y}) -> ({u:.1}, {v:.1})"
                );
            }
        }
        assert_eq!(count_color(&img, PALETTE[2]), 0);
        // Title, labels and ticks are drawn: plenty of text pixels.
        assert!(count_color(&img, TEXT) > 500);
    }

    #[test]
    fn a_line_connects_points_between_markers() {
        // Property: the midpoint of a drawn segment has the series colour (within 1 px).
        let plot = LinePlot::new("")
            .series("", &[0.0, 10.0], &[0.0, 10.0], SeriesStyle::line())
            .legend(false);
        let img = plot.render().unwrap();
        let f = plot.frame().unwrap();
        let (u, v) = f.to_pixel(5.0, 5.0);
        assert!(color_near(&img, u, v, 1, PALETTE[0]));
    }

    #[test]
    fn axes_fit_data_at_nice_ticks_and_fixed_ranges_hold() {
        // Property: automatic ranges enclose the data and end on 1/2/5 multiples; fixed ranges are
        // used as given (exactly).
        let t = Ticks::new((0.13, 9.7), false, 8);
        assert!(t.min <= 0.13 && t.max >= 9.7);
        assert_eq!(t.step, 2.0);
        assert_eq!(t.labels(), ["0", "2", "4", "6", "8", "10"]);
        let t = Ticks::new((0.0, 0.03), false, 7);
        assert_eq!(t.step, 0.005);
        assert_eq!(t.labels()[1], "0.005");
        let f = LinePlot::new("t")
            .series("a", &[1.0, 2.0], &[5.0, 5.0], SeriesStyle::line())
            .y_range(0.0, 7.5)
            .frame()
            .unwrap();
        assert_eq!(f.y_range, (0.0, 7.5));
        // A flat series still has a non-degenerate axis.
        let f = LinePlot::new("t")
            .series("a", &[1.0, 2.0], &[5.0, 5.0], SeriesStyle::line())
            .frame()
            .unwrap();
        assert!(f.y_range.0 < 5.0 && f.y_range.1 > 5.0);
    }

    #[test]
    fn bad_input_is_an_error_naming_the_series() {
        let ok = [1.0, 2.0];
        let nan = [1.0, f64::NAN];
        let cases = [
            (LinePlot::new("p"), "no series"),
            (LinePlot::new("p").series("s", &[], &[], SeriesStyle::line()), "no points"),
            (
                LinePlot::new("p").series("s", &ok, &[1.0], SeriesStyle::line()),
                "xs has 2 values but ys has 1",
            ),
            (LinePlot::new("p").series("s", &ok, &nan, SeriesStyle::line()), "finite"),
            (
                LinePlot::new("p").series("s", &ok, &ok, SeriesStyle::line()).x_range(1.0, 1.0),
                "x_range",
            ),
            (LinePlot::new("p").series("s", &ok, &ok, SeriesStyle::line()).size(10, 10), "size"),
        ];
        for (plot, want) in cases {
            let e = plot.render().unwrap_err().to_string();
            assert!(e.contains(want), "{e:?} should mention {want:?}");
            assert!(plot.save_png("/nonexistent-dir/never.png").is_err());
        }
    }

    #[test]
    fn categorical_x_axis_puts_category_i_at_x_i() {
        // Property: with x_categories the x axis runs from -0.5 to n - 0.5 whatever the data, so
        // the point of category i is drawn at x = i (series colour within 1 px of it); an empty
        // category list is an error.
        let names = ["none", "little-near", "much-far"];
        let plot = LinePlot::new("per condition").x_categories(&names).series(
            "a",
            &[0.0, 1.0, 2.0],
            &[3.0, 1.0, 2.0],
            SeriesStyle::line_markers(),
        );
        let f = plot.frame().unwrap();
        assert_eq!(f.x_range, (-0.5, 2.5));
        let img = plot.render().unwrap();
        for (x, y) in [(0.0, 3.0), (1.0, 1.0), (2.0, 2.0)] {
            let (u, v) = f.to_pixel(x, y);
            assert!(color_near(&img, u, v, 1, PALETTE[0]), "category {x} missing");
        }
        let empty: [&str; 0] = [];
        let e = LinePlot::new("p")
            .x_categories(&empty)
            .series("a", &[0.0], &[1.0], SeriesStyle::markers())
            .render()
            .unwrap_err();
        assert!(e.to_string().contains("x_categories"), "{e}");
    }

    #[test]
    fn grouped_bars_reach_their_values_and_error_bars_their_ends() {
        // Property: a bar is filled in its colour from 0 up to its value (a pixel halfway up and
        // one 3 px below the top have it, one 3 px above the top does not); bars of two series
        // offset within a category do not overlap; the whisker's ends y ± e are drawn in the
        // frame colour; the automatic y axis starts at 0 for bars and reaches y + e.
        let names = ["none", "much-far"];
        let w = 0.35;
        let plot = LinePlot::new("RMSE per bubble condition")
            .x_categories(&names)
            .series_with_errors("a", &[-0.2, 0.8], &[1.0, 2.0], &[0.2, 0.5], SeriesStyle::bars(w))
            .series_with_errors("b", &[0.2, 1.2], &[1.5, 0.5], &[0.1, 0.1], SeriesStyle::bars(w));
        let f = plot.frame().unwrap();
        assert_eq!(f.y_range.0, 0.0);
        assert!(f.y_range.1 >= 2.5);
        let img = plot.render().unwrap();
        for (i, (xs, ys)) in
            [([-0.2, 0.8], [1.0, 2.0]), ([0.2, 1.2], [1.5, 0.5])].iter().enumerate()
        {
            let col = plot.series_color(i).unwrap();
            for (x, y) in xs.iter().zip(ys) {
                // Beside the whisker (a quarter bar width off centre).
                let (u, v) = f.to_pixel(x + w / 4.0, *y);
                let (_, v0) = f.to_pixel(*x, 0.0);
                let px = |v: f64| *img.get_pixel(u.round() as u32, v.round() as u32);
                assert_eq!(px((v + v0) / 2.0), col, "bar {i} at {x}: middle");
                assert_eq!(px(v + 3.0), col, "bar {i} at {x}: below the top");
                assert_ne!(px(v - 3.0), col, "bar {i} at {x}: above the top");
            }
        }
        for (x, y, e) in [(-0.2, 1.0, 0.2), (0.8, 2.0, 0.5), (1.2, 0.5, 0.1)] {
            for end in [y - e, y + e] {
                let (u, v) = f.to_pixel(x, end);
                assert!(color_near(&img, u, v, 1, FRAME), "whisker end {end} at {x}");
            }
        }
        let e = LinePlot::new("p")
            .series_with_errors("s", &[0.0], &[1.0], &[-1.0], SeriesStyle::bars(1.0))
            .render()
            .unwrap_err();
        assert!(e.to_string().contains("error bar 0"), "{e}");
        let e = LinePlot::new("p")
            .series_with_errors("s", &[0.0], &[1.0], &[], SeriesStyle::bars(1.0))
            .render()
            .unwrap_err();
        assert!(e.to_string().contains("0 error bars for 1 points"), "{e}");
        let e = LinePlot::new("p")
            .series("s", &[0.0], &[1.0], SeriesStyle::bars(0.0))
            .render()
            .unwrap_err();
        assert!(e.to_string().contains("bar width"), "{e}");
    }

    #[test]
    fn save_png_writes_a_decodable_png() {
        let dir = std::env::temp_dir().join(format!("uw-plot-test-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let path = dir.join("p.png");
        LinePlot::new("x")
            .size(320, 240)
            .series("a", &[0.0, 1.0], &[1.0, 0.0], SeriesStyle::line())
            .save_png(&path)
            .unwrap();
        let back = image::open(&path).unwrap();
        assert_eq!((back.width(), back.height()), (320, 240));
        std::fs::remove_dir_all(&dir).ok();
    }

    #[test]
    fn font_covers_printable_ascii_and_falls_back_to_question_mark() {
        // Every printable glyph except space has ink; unknown characters draw as '?'.
        for c in 33u8..=126 {
            assert!(glyph(c as char).iter().any(|r| *r != 0), "{:?} is blank", c as char);
        }
        assert_eq!(glyph('µ'), glyph('?'));
    }
}
