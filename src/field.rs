//! Regular 2D grids and per-frame scalar fields on them (docs/method.md §2, §5).
//!
//! All members of a database are gridded onto the same [`Grid2`], so fields can be compared
//! sample by sample (eq. 3, eq. 5).
//!
//! Submodules hold the kernels that make and read such fields: [`grid`] splats particles into
//! a normalised density (eq. 3), [`height`] extracts the water surface height per column (the
//! input of eq. 4), [`sdf`] turns a density frame into a signed distance field (§5) and [`vtk`]
//! writes a frame for inspection in ParaView.

use serde::{Deserialize, Serialize};

pub mod grid;
pub mod height;
pub mod sdf;
pub mod vtk;

/// A regular 2D grid of samples at `origin + (i * cell, j * cell)`, `0 <= i < nx`, `0 <= j < ny`
/// (x = travel direction, y = up). Samples are node-centred: the grid spans
/// `[origin.x, origin.x + (nx - 1) * cell]`.
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
pub struct Grid2 {
    /// World position of sample (0, 0).
    pub origin: [f64; 2],
    /// Distance between neighbouring samples, in metres.
    pub cell: f64,
    /// Samples along x.
    pub nx: usize,
    /// Samples along y.
    pub ny: usize,
}

impl Grid2 {
    /// Number of samples in one frame.
    pub fn len(&self) -> usize {
        self.nx * self.ny
    }

    /// True when the grid holds no sample.
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Flat index of sample (i, j): x varies fastest.
    pub fn index(&self, i: usize, j: usize) -> usize {
        j * self.nx + i
    }

    /// World x of column i.
    pub fn x(&self, i: usize) -> f64 {
        self.origin[0] + i as f64 * self.cell
    }

    /// World y of row j.
    pub fn y(&self, j: usize) -> f64 {
        self.origin[1] + j as f64 * self.cell
    }
}

/// A sequence of scalar fields on one grid, one per output frame.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct Fields {
    /// The grid every frame lives on.
    pub grid: Grid2,
    /// Simulation time of each frame, in seconds.
    #[serde(with = "crate::codec::f64s")]
    pub times: Vec<f64>,
    /// `times.len() * grid.len()` values, frame after frame, each frame in [`Grid2::index`] order.
    #[serde(with = "crate::codec::f32s")]
    pub data: Vec<f32>,
}

impl Fields {
    /// Number of frames.
    pub fn frames(&self) -> usize {
        self.times.len()
    }

    /// The samples of frame `t`.
    pub fn frame(&self, t: usize) -> &[f32] {
        let n = self.grid.len();
        &self.data[t * n..(t + 1) * n]
    }
}
