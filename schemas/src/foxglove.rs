//! Channels Foxglove shows natively, written by the coupler into every
//! recording beside the project's own: the collision counts of each window
//! as a `foxglove.Grid` (rows i, columns j, one float32 per unordered class
//! pair, mirrored), and every process's log lines as `foxglove.Log`.
//!
//! Field names and types follow Foxglove's published message definitions
//! (foxglove/schemas); JSON encoding with bytes as base64 strings marked
//! `"contentEncoding": "base64"`. Enums are plain integers (Foxglove's own
//! schemas write them as `oneOf` of consts, which the Foxglove-subset rule
//! of this project avoids; the decoded values are the same).

use schemars::JsonSchema;
use serde::{Deserialize, Serialize};

#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize, JsonSchema)]
pub struct Time {
    pub sec: u32,
    pub nsec: u32,
}

impl Time {
    pub fn from_ns(ns: u64) -> Self {
        Time {
            sec: (ns / 1_000_000_000) as u32,
            nsec: (ns % 1_000_000_000) as u32,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Vector2 {
    pub x: f64,
    pub y: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Vector3 {
    pub x: f64,
    pub y: f64,
    pub z: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Quaternion {
    pub x: f64,
    pub y: f64,
    pub z: f64,
    pub w: f64,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Pose {
    pub position: Vector3,
    pub orientation: Quaternion,
}

impl Pose {
    pub const IDENTITY: Pose = Pose {
        position: Vector3 {
            x: 0.0,
            y: 0.0,
            z: 0.0,
        },
        orientation: Quaternion {
            x: 0.0,
            y: 0.0,
            z: 0.0,
            w: 1.0,
        },
    };
}

/// foxglove.NumericType values.
pub const UINT16: u8 = 3;
pub const FLOAT32: u8 = 7;

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PackedElementField {
    pub name: String,
    pub offset: u32,
    /// foxglove.NumericType (7 = FLOAT32).
    #[serde(rename = "type")]
    pub numeric_type: u8,
}

mod base64_bytes {
    use base64::Engine;
    use serde::{Deserialize, Deserializer, Serializer};

    pub fn serialize<S: Serializer>(b: &[u8], s: S) -> Result<S::Ok, S::Error> {
        s.serialize_str(&base64::engine::general_purpose::STANDARD.encode(b))
    }

    pub fn deserialize<'de, D: Deserializer<'de>>(d: D) -> Result<Vec<u8>, D::Error> {
        let text = String::deserialize(d)?;
        base64::engine::general_purpose::STANDARD
            .decode(text)
            .map_err(serde::de::Error::custom)
    }
}

/// foxglove.Grid.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Grid {
    pub timestamp: Time,
    pub frame_id: String,
    pub pose: Pose,
    pub column_count: u32,
    pub cell_size: Vector2,
    pub row_stride: u32,
    pub cell_stride: u32,
    pub fields: Vec<PackedElementField>,
    #[serde(with = "base64_bytes")]
    #[schemars(with = "String", extend("contentEncoding" = "base64"))]
    pub data: Vec<u8>,
}

/// foxglove.LogLevel values.
pub const INFO: u8 = 2;
pub const WARNING: u8 = 3;
pub const ERROR: u8 = 4;

/// foxglove.Log.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct Log {
    pub timestamp: Time,
    /// foxglove.LogLevel: 1 DEBUG, 2 INFO, 3 WARNING, 4 ERROR, 5 FATAL.
    pub level: u8,
    pub message: String,
    pub name: String,
    pub file: String,
    pub line: u32,
}

/// The collision grid's side in its frame, whatever its classes (the
/// layout's camera frames [0, 10] × [0, 10]).
pub const COLLISION_GRID_SIDE: f64 = 10.0;

/// The collision counts of a window as a square float32 grid over classes
/// 1..=n (cell (i, j) at row i−1, column j−1; same value at (j, i)), 10 ×
/// 10 units whatever n (cells of 10/n): the layout's camera frames the
/// whole grid as aggregation grows it from 10 classes to 50.
pub fn collision_grid(w: &crate::messages::StatsWindow, timestamp_ns: u64) -> Grid {
    let n = w.pairs.iter().map(|p| p.j).max().unwrap_or(1) as usize;
    let mut cells = vec![0f32; n * n];
    for p in &w.pairs {
        let (i, j) = (p.i as usize - 1, p.j as usize - 1);
        cells[i * n + j] = p.collisions as f32;
        cells[j * n + i] = p.collisions as f32;
    }
    Grid {
        timestamp: Time::from_ns(timestamp_ns),
        frame_id: "collisions".into(),
        pose: Pose::IDENTITY,
        column_count: n as u32,
        cell_size: Vector2 {
            x: COLLISION_GRID_SIDE / n as f64,
            y: COLLISION_GRID_SIDE / n as f64,
        },
        row_stride: 4 * n as u32,
        cell_stride: 4,
        fields: vec![PackedElementField {
            name: "collisions".into(),
            offset: 0,
            numeric_type: FLOAT32,
        }],
        data: cells.iter().flat_map(|c| c.to_le_bytes()).collect(),
    }
}

/// foxglove.PointCloud.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize, JsonSchema)]
pub struct PointCloud {
    pub timestamp: Time,
    pub frame_id: String,
    pub pose: Pose,
    pub point_stride: u32,
    pub fields: Vec<PackedElementField>,
    #[serde(with = "base64_bytes")]
    #[schemars(with = "String", extend("contentEncoding" = "base64"))]
    pub data: Vec<u8>,
}

/// One particle of a snapshot: position (m), class, diameter (m).
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct ParticlePoint {
    pub x: f32,
    pub y: f32,
    pub z: f32,
    pub class: f32,
    pub diameter: f32,
}

/// The bed's particles as a point cloud in frame `bed` (x width, y depth,
/// z up, metres): float32 x, y, z and the uint16 class (the diameter
/// follows from it: d = d0 · class^⅓), 14 bytes a point, and Foxglove's 3D
/// panel colours by class. Positions are rounded to 2⁻¹⁷ m (7.6 µm, under
/// 1 % of a 1 mm sphere): the rounded float32s end in zero bits, which
/// the recording's zstd removes, halving the file (the 15000-sphere bed at
/// 10 snapshots a second fits the 50 MB budget for 30 s).
pub fn particle_cloud(points: &[ParticlePoint], timestamp_ns: u64) -> PointCloud {
    const STRIDE: u32 = 14;
    let mut data = Vec::with_capacity(points.len() * STRIDE as usize);
    for p in points {
        for v in [p.x, p.y, p.z] {
            data.extend_from_slice(&quantize(v).to_le_bytes());
        }
        data.extend_from_slice(&(p.class.round().clamp(0.0, 65535.0) as u16).to_le_bytes());
    }
    let field = |name: &str, offset: u32, numeric_type: u8| PackedElementField {
        name: name.into(),
        offset,
        numeric_type,
    };
    PointCloud {
        timestamp: Time::from_ns(timestamp_ns),
        frame_id: "bed".into(),
        pose: Pose::IDENTITY,
        point_stride: STRIDE,
        fields: vec![
            field("x", 0, FLOAT32),
            field("y", 4, FLOAT32),
            field("z", 8, FLOAT32),
            field("class", 12, UINT16),
        ],
        data,
    }
}
/// A position rounded to a multiple of 2⁻¹⁷ m (exact in float32).
fn quantize(v: f32) -> f32 {
    const STEP: f32 = 1.0 / 131_072.0;
    (v / STEP).round() * STEP
}

/// The gas of a pseudo-3D bed as a float32 grid in frame `bed`: columns
/// along x, rows up the height (the grid plane turned into x–z by a
/// quarter turn about x), one cell per gas cell, fields `porosity`,
/// `gas_speed_m_s` and `pressure_pa`. The plane stands at y = `behind_y_m`
/// (the back wall), so that a front view (from −y) sees the particles in
/// front of it.
pub fn gas_grid(
    (nx, dx, dz): (usize, f64, f64),
    behind_y_m: f64,
    fields: &[(&str, &[f32])],
    timestamp_ns: u64,
) -> Grid {
    let cells = fields.first().map_or(0, |f| f.1.len());
    let stride = 4 * fields.len() as u32;
    let mut data = Vec::with_capacity(cells * stride as usize);
    for c in 0..cells {
        for (_, v) in fields {
            data.extend_from_slice(&v[c].to_le_bytes());
        }
    }
    let h = std::f64::consts::FRAC_1_SQRT_2;
    Grid {
        timestamp: Time::from_ns(timestamp_ns),
        frame_id: "bed".into(),
        pose: Pose {
            position: Vector3 {
                x: 0.0,
                y: behind_y_m,
                z: 0.0,
            },
            // +90° about x: the grid's y (rows) points up the bed
            orientation: Quaternion {
                x: h,
                y: 0.0,
                z: 0.0,
                w: h,
            },
        },
        column_count: nx as u32,
        cell_size: Vector2 { x: dx, y: dz },
        row_stride: stride * nx as u32,
        cell_stride: stride,
        fields: fields
            .iter()
            .enumerate()
            .map(|(k, (name, _))| PackedElementField {
                name: (*name).into(),
                offset: 4 * k as u32,
                numeric_type: FLOAT32,
            })
            .collect(),
        data,
    }
}
