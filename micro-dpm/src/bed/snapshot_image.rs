//! A front view of the bed (x across, z up) as an RGB image: each particle
//! a disc of its own radius coloured by its class, drawn back to front, so
//! that bubbles (regions without particles) show as the dark background.
//! Pure: the binary writes the PNG.

use schemas::foxglove::ParticlePoint;

/// An RGB8 image, row 0 at the top.
#[derive(Debug, Clone, PartialEq)]
pub struct Image {
    pub width: u32,
    pub height: u32,
    pub rgb: Vec<u8>,
}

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

/// Renders `points` of a bed `width_m` × `height_m` at `px_per_m`, the
/// colour scale running over classes 1..=`classes`.
pub fn front_view(
    points: &[ParticlePoint],
    width_m: f64,
    height_m: f64,
    px_per_m: f64,
    classes: u32,
) -> Image {
    let (w, h) = (
        (width_m * px_per_m).round().max(1.0) as u32,
        (height_m * px_per_m).round().max(1.0) as u32,
    );
    let mut rgb = vec![24u8; (w * h * 3) as usize];
    let mut order: Vec<usize> = (0..points.len()).collect();
    // the viewer is at y = 0: the deepest particles first
    order.sort_by(|&a, &b| points[b].y.total_cmp(&points[a].y));
    for &k in &order {
        let p = &points[k];
        let (cx, cz) = (p.x as f64 * px_per_m, (height_m - p.z as f64) * px_per_m);
        let r = 0.5 * p.diameter as f64 * px_per_m;
        let colour = class_colour(p.class as u32, classes);
        let (x0, x1) = (
            (cx - r).floor().max(0.0) as u32,
            ((cx + r).ceil() as u32).min(w),
        );
        let (z0, z1) = (
            (cz - r).floor().max(0.0) as u32,
            ((cz + r).ceil() as u32).min(h),
        );
        for py in z0..z1 {
            for px in x0..x1 {
                let (dx, dz) = (px as f64 + 0.5 - cx, py as f64 + 0.5 - cz);
                let d2 = dx * dx + dz * dz;
                if d2 <= r * r {
                    // a darker rim so that touching discs stay apart
                    let rim = d2 > (r - 1.0).max(0.0).powi(2);
                    let c = if rim { colour.map(|v| v / 2) } else { colour };
                    let at = ((py * w + px) * 3) as usize;
                    rgb[at..at + 3].copy_from_slice(&c);
                }
            }
        }
    }
    Image {
        width: w,
        height: h,
        rgb,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_particle_is_drawn_where_it_is_in_its_class_colour() {
        let p = ParticlePoint {
            x: 0.01,
            y: 0.005,
            z: 0.02,
            class: 3.0,
            diameter: 0.004,
        };
        let img = front_view(&[p], 0.02, 0.03, 1000.0, 5);
        assert_eq!((img.width, img.height), (20, 30));
        // centre pixel: x = 10 px, z = 20 mm → row 30 − 20 = 10
        let at = ((10 * img.width + 10) * 3) as usize;
        assert_eq!(&img.rgb[at..at + 3], &class_colour(3, 5));
        // far away: background
        assert_eq!(&img.rgb[0..3], &[24, 24, 24]);
    }

    #[test]
    fn the_front_particle_covers_the_one_behind() {
        let back = ParticlePoint {
            x: 0.01,
            y: 0.008,
            z: 0.01,
            class: 1.0,
            diameter: 0.004,
        };
        let front = ParticlePoint {
            y: 0.002,
            class: 15.0,
            ..back
        };
        for pts in [[back, front], [front, back]] {
            let img = front_view(&pts, 0.02, 0.02, 1000.0, 15);
            let at = ((10 * img.width + 10) * 3) as usize;
            assert_eq!(&img.rgb[at..at + 3], &class_colour(15, 15));
        }
    }
}
