//! A picture of the bed at one time, as an RGB image: a header with the
//! time and the scene, two panels of the bed (x across, z up) and a legend.
//!
//! * The **front view**: each particle a disc of its own radius coloured by
//!   its class, drawn back to front, so that a pseudo-3D bed's bubbles
//!   (regions without particles) show as the panel's light background.
//! * The **depth view**: the solids fraction along each line of sight
//!   through the bed's depth (Σ of the spheres' chords over the depth, grey
//!   from 0 = white to 1 = black). A 3D bed's front view shows only its
//!   front layer; its bubbles show here.
//! * The **legend**: one swatch per class of the start, one for the merged
//!   particles (drawn in [`MERGED`], whatever their class: their size
//!   tells it) once there are any, the grey scale of the depth view, and a
//!   scale bar.
//!
//! Pure: the font comes in as bytes, the binary writes the PNG.

use ab_glyph::{Font, FontRef, PxScale, ScaleFont, point};
use schemas::foxglove::ParticlePoint;

/// An RGB8 image, row 0 at the top.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

/// The canvas around the panels.
pub const PAPER: [u8; 3] = [255, 255, 255];
/// A front-view panel where no particle is: a bubble, or above the bed.
pub const PANEL: [u8; 3] = [236, 236, 236];
/// Text, frames and the scale bar.
pub const INK: [u8; 3] = [20, 20, 20];

/// A perceptually ordered palette (viridis), dark to light.
const PALETTE: [[u8; 3]; 15] = [
    [68, 1, 84],
    [72, 26, 108],
    [71, 47, 125],
    [65, 68, 135],
    [57, 86, 140],
    [49, 104, 142],
    [42, 120, 142],
    [35, 136, 142],
    [31, 152, 139],
    [34, 168, 132],
    [53, 183, 121],
    [84, 197, 104],
    [122, 209, 81],
    [165, 219, 54],
    [253, 231, 37],
];

/// Particles made by a merge, whatever their class: a red outside the
/// viridis scale, so that a merged particle of class 3 does not pass for
/// one of the start's.
pub const MERGED: [u8; 3] = [215, 48, 39];

/// The colour of `class` on a scale from class 1 (darkest) to `classes`
/// (lightest); larger classes (merged particles) take the lightest.
pub fn class_colour(class: u32, classes: u32) -> [u8; 3] {
    let t = if classes <= 1 {
        1.0
    } else {
        ((class.max(1) - 1) as f64 / (classes - 1) as f64).min(1.0)
    };
    PALETTE[(t * (PALETTE.len() - 1) as f64).round() as usize]
}

/// The grey of a line-of-sight solids fraction (clamped to [0, 1]): white
/// at 0, near black at 1.
pub fn fraction_grey(fraction: f64) -> [u8; 3] {
    let g = (250.0 - 240.0 * fraction.clamp(0.0, 1.0)).round() as u8;
    [g, g, g]
}

impl Image {
    pub fn new(width: u32, height: u32, colour: [u8; 3]) -> Image {
        let mut rgb = Vec::with_capacity((width * height * 3) as usize);
        for _ in 0..width * height {
            rgb.extend_from_slice(&colour);
        }
        Image { width, height, rgb }
    }

    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let at = ((y * self.width + x) * 3) as usize;
        [self.rgb[at], self.rgb[at + 1], self.rgb[at + 2]]
    }

    fn put(&mut self, x: i64, y: i64, colour: [u8; 3]) {
        if x >= 0 && y >= 0 && (x as u32) < self.width && (y as u32) < self.height {
            let at = ((y as u32 * self.width + x as u32) * 3) as usize;
            self.rgb[at..at + 3].copy_from_slice(&colour);
        }
    }

    /// Mixes `colour` into the pixel with weight `alpha` ∈ [0, 1].
    fn blend(&mut self, x: i64, y: i64, colour: [u8; 3], alpha: f32) {
        if x >= 0 && y >= 0 && (x as u32) < self.width && (y as u32) < self.height {
            let old = self.pixel(x as u32, y as u32);
            let a = alpha.clamp(0.0, 1.0);
            let mixed: [u8; 3] = std::array::from_fn(|k| {
                (old[k] as f32 * (1.0 - a) + colour[k] as f32 * a).round() as u8
            });
            self.put(x, y, mixed);
        }
    }

    pub fn fill_rect(&mut self, x: i64, y: i64, w: u32, h: u32, colour: [u8; 3]) {
        for py in y..y + h as i64 {
            for px in x..x + w as i64 {
                self.put(px, py, colour);
            }
        }
    }

    /// A one-pixel frame just outside the rectangle (x, y, w, h).
    fn frame(&mut self, x: i64, y: i64, w: u32, h: u32, colour: [u8; 3]) {
        let (x1, y1) = (x + w as i64, y + h as i64);
        for px in x - 1..=x1 {
            self.put(px, y - 1, colour);
            self.put(px, y1, colour);
        }
        for py in y..y1 {
            self.put(x - 1, py, colour);
            self.put(x1, py, colour);
        }
    }

    /// Copies `other` with its top-left corner at (x, y).
    pub fn blit(&mut self, other: &Image, x: i64, y: i64) {
        for py in 0..other.height {
            for px in 0..other.width {
                self.put(x + px as i64, y + py as i64, other.pixel(px, py));
            }
        }
    }
}

/// The outer size of the bed, m.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BedBox {
    pub width_m: f64,
    pub depth_m: f64,
    pub height_m: f64,
}

fn panel_size(bed: BedBox, px_per_m: f64) -> (u32, u32) {
    (
        (bed.width_m * px_per_m).round().max(1.0) as u32,
        (bed.height_m * px_per_m).round().max(1.0) as u32,
    )
}

/// Calls `f(px, py, d2, r)` for each pixel of `p`'s disc in a panel of
/// `w` × `h` pixels (d2: the squared distance of the pixel's centre from
/// the disc's centre, px²; r: the disc's radius, px).
fn for_disc(
    p: &ParticlePoint,
    px_per_m: f64,
    (w, h): (u32, u32),
    mut f: impl FnMut(u32, u32, f64, f64),
) {
    let height_px = h as f64;
    let (cx, cz) = (p.x as f64 * px_per_m, height_px - p.z as f64 * px_per_m);
    let r = 0.5 * p.diameter as f64 * px_per_m;
    let (x0, x1) = (
        (cx - r).floor().max(0.0) as u32,
        ((cx + r).ceil().max(0.0) as u32).min(w),
    );
    let (z0, z1) = (
        (cz - r).floor().max(0.0) as u32,
        ((cz + r).ceil().max(0.0) as u32).min(h),
    );
    for py in z0..z1 {
        for px in x0..x1 {
            let (dx, dz) = (px as f64 + 0.5 - cx, py as f64 + 0.5 - cz);
            let d2 = dx * dx + dz * dz;
            if d2 <= r * r {
                f(px, py, d2, r);
            }
        }
    }
}

/// The front view of `points` at `px_per_m`, the colour scale running over
/// classes 1..=`classes`, the particles `merged` flags in [`MERGED`]; the
/// viewer is at y = 0.
pub fn front_view(
    points: &[ParticlePoint],
    merged: &[bool],
    bed: BedBox,
    px_per_m: f64,
    classes: u32,
) -> Image {
    let (w, h) = panel_size(bed, px_per_m);
    let mut img = Image::new(w, h, PANEL);
    let mut order: Vec<usize> = (0..points.len()).collect();
    // the deepest particles first, so that the front ones cover them
    order.sort_by(|&a, &b| points[b].y.total_cmp(&points[a].y));
    for &k in &order {
        let p = &points[k];
        let colour = if merged.get(k).copied().unwrap_or(false) {
            MERGED
        } else {
            class_colour(p.class as u32, classes)
        };
        for_disc(p, px_per_m, (w, h), |px, py, d2, r| {
            // a darker rim so that touching discs stay apart
            let rim = d2 > (r - 1.0).max(0.0).powi(2);
            img.put(
                px as i64,
                py as i64,
                if rim { colour.map(|v| v / 2) } else { colour },
            );
        });
    }
    img
}

/// The solids fraction along each pixel's line of sight through the depth:
/// Σ over the spheres it crosses of the chord 2√(r² − ρ²), over the depth.
pub fn depth_fractions(
    points: &[ParticlePoint],
    bed: BedBox,
    px_per_m: f64,
) -> (u32, u32, Vec<f64>) {
    let (w, h) = panel_size(bed, px_per_m);
    let mut solid_m = vec![0.0f64; (w * h) as usize];
    for p in points {
        for_disc(p, px_per_m, (w, h), |px, py, d2, r| {
            solid_m[(py * w + px) as usize] += 2.0 * (r * r - d2).max(0.0).sqrt() / px_per_m;
        });
    }
    let fractions = solid_m.into_iter().map(|s| s / bed.depth_m).collect();
    (w, h, fractions)
}

/// The depth view: [`depth_fractions`] in [`fraction_grey`].
pub fn depth_view(points: &[ParticlePoint], bed: BedBox, px_per_m: f64) -> Image {
    let (w, h, fractions) = depth_fractions(points, bed, px_per_m);
    let mut img = Image::new(w, h, PAPER);
    for (k, f) in fractions.into_iter().enumerate() {
        img.put(
            (k as u32 % w) as i64,
            (k as u32 / w) as i64,
            fraction_grey(f),
        );
    }
    img
}

/// Text laid out in one font at one size.
pub struct Pen<'f> {
    font: FontRef<'f>,
    size_px: f32,
}

impl<'f> Pen<'f> {
    pub fn new(font_bytes: &'f [u8], size_px: f32) -> Result<Pen<'f>, String> {
        let font = FontRef::try_from_slice(font_bytes)
            .map_err(|e| format!("the font is not a TrueType font: {e}"))?;
        Ok(Pen { font, size_px })
    }

    /// The advance width of `text`, px.
    pub fn width(&self, text: &str) -> u32 {
        let s = self.font.as_scaled(PxScale::from(self.size_px));
        text.chars()
            .map(|c| s.h_advance(s.glyph_id(c)))
            .sum::<f32>()
            .ceil() as u32
    }

    /// The line height, px.
    pub fn line_px(&self) -> u32 {
        let s = self.font.as_scaled(PxScale::from(self.size_px));
        (s.ascent() - s.descent()).ceil() as u32
    }

    /// Draws `text` with its top-left corner at (x, y).
    pub fn write(&self, img: &mut Image, x: i64, y: i64, text: &str, colour: [u8; 3]) {
        let scale = PxScale::from(self.size_px);
        let s = self.font.as_scaled(scale);
        let baseline = y as f32 + s.ascent();
        let mut caret = x as f32;
        for c in text.chars() {
            let id = s.glyph_id(c);
            let glyph = id.with_scale_and_position(scale, point(caret, baseline));
            caret += s.h_advance(id);
            if let Some(outline) = self.font.outline_glyph(glyph) {
                let b = outline.px_bounds();
                outline.draw(|gx, gy, a| {
                    img.blend(
                        b.min.x as i64 + gx as i64,
                        b.min.y as i64 + gy as i64,
                        colour,
                        a,
                    );
                });
            }
        }
    }
}

/// What a picture shows besides the particles.
#[derive(Debug, Clone, Copy)]
pub struct Caption<'a> {
    pub scene: &'a str,
    pub time_s: f64,
    /// The scene's classes (the colour scale's end).
    pub classes: u32,
}

/// Where the parts of a picture go, px.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Layout {
    pub width: u32,
    pub height: u32,
    /// The header strip (time, scene): rows 0..header_px.
    pub header_px: u32,
    /// Top-left corners of the front and the depth panels.
    pub front: (u32, u32),
    pub depth: (u32, u32),
    /// Each panel's size (the bed at px_per_m).
    pub panel: (u32, u32),
    /// The legend's left edge.
    pub legend_x: u32,
    /// The scale bar: its left end, row, length (px) and length (mm).
    pub scale_bar: (u32, u32, u32, u32),
}

const MARGIN: u32 = 12;
const FONT_PX: f32 = 15.0;
const SWATCH: u32 = 14;
const GREY_BAR: u32 = 120;

/// The scale bar's length, mm: 1, 2 or 5 times a power of ten, the longest
/// that is at most 120 px.
pub fn scale_bar_mm(px_per_m: f64) -> u32 {
    let px_per_mm = px_per_m / 1000.0;
    let mut best = 1;
    for decade in [1u32, 10, 100, 1000] {
        for m in [1u32, 2, 5] {
            if (m * decade) as f64 * px_per_mm <= 120.0 {
                best = m * decade;
            }
        }
    }
    best
}

/// The legend's rows: a swatch per class of the start, and one for the
/// merged particles when there are any.
fn swatch_labels(merged: &[bool], classes: u32) -> Vec<([u8; 3], String)> {
    let mut rows: Vec<([u8; 3], String)> = (1..=classes.max(1))
        .map(|c| (class_colour(c, classes), c.to_string()))
        .collect();
    if merged.contains(&true) {
        rows.push((MERGED, "merged".to_owned()));
    }
    rows
}

/// Lays out a picture of a bed `bed` at `px_per_m` with `rows` swatches.
pub fn layout(pen: &Pen, bed: BedBox, px_per_m: f64, rows: u32) -> Layout {
    let line = pen.line_px();
    let header_px = MARGIN + 2 * line + 6;
    let panel = panel_size(bed, px_per_m);
    let top = header_px + line + 4;
    let front = (MARGIN + 1, top);
    let gap = (2 * MARGIN).max(pen.width("solids fraction") / 2);
    let depth = (front.0 + panel.0 + gap, top);
    let legend_x = depth.0 + panel.0 + 2 * MARGIN;
    // legend: "class", the swatches, a gap, "solids fraction", the grey bar
    // with three ticks, a gap, the scale bar and its label
    let swatches = line + rows * (SWATCH.max(line) + 2);
    let grey = line + 4 + GREY_BAR + line;
    let mm = scale_bar_mm(px_per_m);
    let bar_px = (mm as f64 * px_per_m / 1000.0).round() as u32;
    let scale_row = top + swatches + MARGIN + grey + 2 * MARGIN;
    let legend_w = pen
        .width("solids fraction")
        .max(bar_px)
        .max(SWATCH + 6 + pen.width("merged"))
        .max(pen.width("through the depth"));
    let width = legend_x + legend_w + MARGIN;
    let height = (top + panel.1).max(scale_row + 6 + line) + MARGIN;
    Layout {
        width,
        height,
        header_px,
        front,
        depth,
        panel,
        legend_x,
        scale_bar: (legend_x, scale_row, bar_px, mm),
    }
}

/// The whole picture: header, front and depth views, legend; `merged`
/// flags the points made by a merge.
pub fn picture(
    points: &[ParticlePoint],
    merged: &[bool],
    bed: BedBox,
    px_per_m: f64,
    caption: Caption,
    font_bytes: &[u8],
) -> Result<Image, String> {
    let pen = Pen::new(font_bytes, FONT_PX)?;
    let rows = swatch_labels(merged, caption.classes);
    let l = layout(&pen, bed, px_per_m, rows.len() as u32);
    let line = pen.line_px();
    let mut img = Image::new(l.width, l.height, PAPER);
    pen.write(
        &mut img,
        MARGIN as i64,
        MARGIN as i64,
        &format!("t = {:.3} s", caption.time_s),
        INK,
    );
    pen.write(
        &mut img,
        MARGIN as i64,
        (MARGIN + line + 2) as i64,
        &format!("{}   {} particles", caption.scene, points.len()),
        INK,
    );
    let titles_y = (l.header_px) as i64;
    pen.write(
        &mut img,
        l.front.0 as i64,
        titles_y,
        "classes, front view",
        INK,
    );
    pen.write(&mut img, l.depth.0 as i64, titles_y, "solids fraction", INK);
    pen.write(
        &mut img,
        l.depth.0 as i64 + pen.width("solids fraction ") as i64,
        titles_y,
        "through the depth",
        INK,
    );
    for (at, panel) in [
        (
            l.front,
            front_view(points, merged, bed, px_per_m, caption.classes),
        ),
        (l.depth, depth_view(points, bed, px_per_m)),
    ] {
        img.blit(&panel, at.0 as i64, at.1 as i64);
        img.frame(at.0 as i64, at.1 as i64, l.panel.0, l.panel.1, INK);
    }
    // the legend
    let x = l.legend_x as i64;
    let mut y = l.front.1 as i64;
    pen.write(&mut img, x, y, "class", INK);
    y += line as i64;
    let row_h = SWATCH.max(line) + 2;
    for (colour, label) in &rows {
        img.fill_rect(x, y + 1, SWATCH, SWATCH, *colour);
        pen.write(&mut img, x + SWATCH as i64 + 6, y, label, INK);
        y += row_h as i64;
    }
    y += MARGIN as i64;
    pen.write(&mut img, x, y, "solids fraction", INK);
    y += line as i64 + 4;
    for k in 0..GREY_BAR {
        let f = 1.0 - k as f64 / (GREY_BAR - 1) as f64;
        img.fill_rect(x, y + k as i64, SWATCH, 1, fraction_grey(f));
    }
    img.frame(x, y, SWATCH, GREY_BAR, INK);
    for (f, label) in [(1.0, "1"), (0.5, "0.5"), (0.0, "0")] {
        let ty = y + ((1.0 - f) * (GREY_BAR - 1) as f64).round() as i64 - line as i64 / 2;
        pen.write(&mut img, x + SWATCH as i64 + 6, ty, label, INK);
    }
    let (bx, by, bar_px, mm) = l.scale_bar;
    img.fill_rect(bx as i64, by as i64, bar_px, 3, INK);
    pen.write(&mut img, bx as i64, by as i64 + 6, &format!("{mm} mm"), INK);
    Ok(img)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn font() -> &'static [u8] {
        schemas::chart::font_bytes().expect("the chart font (fonts-dejavu-core)")
    }

    const BOX: BedBox = BedBox {
        width_m: 0.02,
        depth_m: 0.004,
        height_m: 0.03,
    };

    fn sphere(x: f32, y: f32, z: f32, class: f32) -> ParticlePoint {
        ParticlePoint {
            x,
            y,
            z,
            class,
            diameter: 0.004,
        }
    }

    #[test]
    fn a_particle_is_drawn_where_it_is_in_its_class_colour() {
        let one = [sphere(0.01, 0.002, 0.02, 3.0)];
        let img = front_view(&one, &[false], BOX, 1000.0, 5);
        assert_eq!((img.width, img.height), (20, 30));
        // centre pixel: x = 10 px, z = 20 mm → row 30 − 20 = 10
        assert_eq!(img.pixel(10, 10), class_colour(3, 5));
        // far away: the panel's background
        assert_eq!(img.pixel(0, 0), PANEL);
        // the same particle made by a merge: the merged colour, not class 3's
        let img = front_view(&one, &[true], BOX, 1000.0, 5);
        assert_eq!(img.pixel(10, 10), MERGED);
        assert!((1..=15).all(|c| class_colour(c, 15) != MERGED));
    }

    #[test]
    fn the_front_particle_covers_the_one_behind() {
        let back = sphere(0.01, 0.008, 0.01, 1.0);
        let front = ParticlePoint {
            y: 0.002,
            class: 15.0,
            ..back
        };
        for pts in [[back, front], [front, back]] {
            let img = front_view(&pts, &[false; 2], BOX, 1000.0, 15);
            assert_eq!(img.pixel(10, 20), class_colour(15, 15));
        }
    }

    /// One sphere as deep as the bed is solid through the depth at its
    /// centre; two behind each other in a bed twice as deep likewise; one of
    /// them alone is half; beside the sphere nothing is solid.
    #[test]
    fn the_depth_view_sums_the_chords_over_the_depth() {
        let px = 10_000.0; // 0.1 mm pixels: the centre pixel's chord is 0.9997 d
        let one = sphere(0.01, 0.002, 0.015, 1.0);
        let centre = |pts: &[ParticlePoint], b: BedBox| {
            let (w, _, f) = depth_fractions(pts, b, px);
            (f[(150 * w + 100) as usize], f[(150 * w + 20) as usize])
        };
        let (c, beside) = centre(&[one], BOX);
        assert!((c - 1.0).abs() < 1e-3 && beside == 0.0, "{c} {beside}");
        let deep = BedBox {
            depth_m: 0.008,
            ..BOX
        };
        let two = [one, ParticlePoint { y: 0.006, ..one }];
        let (c2, _) = centre(&two, deep);
        let (c1, _) = centre(&[one], deep);
        assert!(
            (c2 - 1.0).abs() < 1e-3 && (c1 - 0.5).abs() < 1e-3,
            "{c2} {c1}"
        );
        // and the chord law off the axis: 2√(r² − ρ²) over the depth, the
        // pixel's centre 1.05 mm across and 0.05 mm up from the sphere's
        let (w, _, f) = depth_fractions(&[one], BOX, px);
        let off = f[(150 * w + 110) as usize];
        let rho2: f64 = 1.05e-3f64.powi(2) + 0.05e-3f64.powi(2);
        let want = 2.0 * (4e-6 - rho2).sqrt() / 0.004;
        // (the points are f32: ~1e-9 m in ρ and r moves the fraction ~3e-7)
        assert!((off - want).abs() < 1e-5, "{off} {want}");
        let img = depth_view(&[one], BOX, px);
        assert_eq!(img.pixel(100, 150), fraction_grey(c));
        assert_eq!(img.pixel(20, 150), fraction_grey(0.0));
    }

    #[test]
    fn the_scale_bar_is_one_two_or_five_and_fits() {
        assert_eq!(scale_bar_mm(4000.0), 20); // 4 px/mm: 20 mm = 80 px, 50 mm would be 200
        assert_eq!(scale_bar_mm(8000.0), 10); // 80 px, 20 mm would be 160
        assert_eq!(scale_bar_mm(1000.0), 100);
        assert_eq!(scale_bar_mm(30_000.0), 2);
    }

    /// The picture shows each class's swatch, the scale bar at its length,
    /// and the time: two times give pictures that differ in the header only.
    #[test]
    fn the_picture_has_a_legend_a_scale_bar_and_its_time() {
        let pts: Vec<ParticlePoint> = (0..5)
            .map(|k| sphere(0.002 + 0.004 * k as f32, 0.002, 0.003, k as f32 + 1.0))
            .collect();
        let cap = Caption {
            scene: "test bed",
            time_s: 1.5,
            classes: 5,
        };
        let px = 8000.0;
        let img = picture(&pts, &[false; 5], BOX, px, cap, font()).unwrap();
        let pen = Pen::new(font(), FONT_PX).unwrap();
        let l = layout(&pen, BOX, px, 5);
        assert_eq!((img.width, img.height), (l.width, l.height));
        // every class's colour fills a swatch in the legend
        for c in 1..=5 {
            let colour = class_colour(c, 5);
            let in_legend = (l.legend_x..l.width)
                .flat_map(|x| (0..l.height).map(move |y| (x, y)))
                .filter(|&(x, y)| img.pixel(x, y) == colour)
                .count();
            assert!(
                in_legend >= (SWATCH * SWATCH) as usize,
                "class {c}: {in_legend} px"
            );
        }
        // the scale bar: 10 mm at 8 px/mm, a run of exactly 80 ink pixels
        let (bx, by, bar_px, mm) = l.scale_bar;
        assert_eq!((bar_px, mm), (80, 10));
        let run = (bx..l.width)
            .take_while(|&x| img.pixel(x, by + 1) == INK)
            .count();
        assert_eq!(run, 80);
        // the panels hold the bed's views
        let front = front_view(&pts, &[false; 5], BOX, px, 5);
        assert_eq!(
            img.pixel(l.front.0 + 16, l.front.1 + 216),
            front.pixel(16, 216)
        );
        // another time: the header differs, nothing else
        let later = picture(
            &pts,
            &[false; 5],
            BOX,
            px,
            Caption { time_s: 2.5, ..cap },
            font(),
        )
        .unwrap();
        let mut header_diffs = 0;
        for y in 0..img.height {
            for x in 0..img.width {
                if img.pixel(x, y) != later.pixel(x, y) {
                    assert!(y < l.header_px, "({x}, {y}) differs below the header");
                    header_diffs += 1;
                }
            }
        }
        assert!(header_diffs > 10, "{header_diffs}");
    }

    /// The legend has a swatch per class of the start, and a "merged" one
    /// in the merged colour only once a particle is flagged merged.
    #[test]
    fn merged_particles_have_their_own_swatch() {
        let rows = swatch_labels(&[false, true], 5);
        assert_eq!(rows.len(), 6);
        assert_eq!(rows.last().unwrap(), &(MERGED, "merged".to_owned()));
        assert_eq!(rows[4], (class_colour(5, 5), "5".to_owned()));
        assert_eq!(swatch_labels(&[false, false], 5).len(), 5);
    }
}
