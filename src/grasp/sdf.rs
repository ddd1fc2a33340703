//! The object's signed distance on a regular grid, trilinear, filled lazily: the energies of
//! the synthesiser ([`super::synth`]) and the refinement ([`super::refine`]) sample it where
//! the hand is, which is a thin band of the grid, so a node is computed (with the exact
//! inside test of [`ObjectShape::query`]) the first time a sample needs it. Filling the whole
//! grid up front cost more than a refinement of 20 grasps. Hand-written: no crate offers a
//! lazily evaluated, thread-shared grid over an arbitrary distance oracle.

use std::sync::atomic::{AtomicU32, Ordering};

use glam::Vec3;

use super::object::ObjectShape;

/// The bit pattern of a node not yet computed (a NaN no query returns).
const UNSET: u32 = 0x7fc0_dead;

/// A lazily filled signed-distance grid over an object's padded bounding box.
pub(super) struct SdfGrid<'a> {
    object: &'a ObjectShape,
    origin: Vec3,
    cell: f32,
    dims: [usize; 3],
    /// `f32` bits per node, [`UNSET`] until first needed. Races between threads are benign:
    /// both compute the same value.
    values: Vec<AtomicU32>,
}

impl<'a> SdfGrid<'a> {
    /// A grid of `cell` metres over the object's box padded by `pad`, the cell enlarged so
    /// that no axis has more than `max_cells` cells.
    pub(super) fn new(object: &'a ObjectShape, cell: f32, pad: f32, max_cells: usize) -> Self {
        let aabb = object.aabb();
        let lo = aabb.mins - Vec3::splat(pad);
        let ext = aabb.maxs - aabb.mins + Vec3::splat(2.0 * pad);
        let cell = cell.max(ext.max_element() / max_cells.max(1) as f32);
        let dims = [0, 1, 2].map(|a| (ext[a] / cell).ceil() as usize + 1);
        let n = dims[0] * dims[1] * dims[2];
        Self {
            object,
            origin: lo,
            cell,
            dims,
            values: (0..n).map(|_| AtomicU32::new(UNSET)).collect(),
        }
    }

    /// The cell size, metres.
    pub(super) fn cell(&self) -> f32 {
        self.cell
    }

    fn node(&self, x: usize, y: usize, z: usize) -> f32 {
        let i = x + self.dims[0] * (y + self.dims[1] * z);
        let bits = self.values[i].load(Ordering::Relaxed);
        if bits != UNSET {
            return f32::from_bits(bits);
        }
        let p = self.origin + Vec3::new(x as f32, y as f32, z as f32) * self.cell;
        let v = self.object.query(p.to_array()).signed();
        self.values[i].store(v.to_bits(), Ordering::Relaxed);
        v
    }

    /// Signed distance (negative inside, metres) and its gradient; `None` outside the grid
    /// (outside the object by at least the pad).
    pub(super) fn sample(&self, p: Vec3) -> Option<(f32, Vec3)> {
        let g = (p - self.origin) / self.cell;
        let [nx, ny, nz] = self.dims;
        if g.min_element() < 0.0
            || g.x >= (nx - 1) as f32
            || g.y >= (ny - 1) as f32
            || g.z >= (nz - 1) as f32
        {
            return None;
        }
        let (i, j, k) = (g.x as usize, g.y as usize, g.z as usize);
        let f = g - Vec3::new(i as f32, j as f32, k as f32);
        let at = |a: usize, b: usize, c: usize| self.node(i + a, j + b, k + c);
        let c000 = at(0, 0, 0);
        let c100 = at(1, 0, 0);
        let c010 = at(0, 1, 0);
        let c110 = at(1, 1, 0);
        let c001 = at(0, 0, 1);
        let c101 = at(1, 0, 1);
        let c011 = at(0, 1, 1);
        let c111 = at(1, 1, 1);
        let lerp = |a: f32, b: f32, t: f32| a + (b - a) * t;
        let c00 = lerp(c000, c100, f.x);
        let c10 = lerp(c010, c110, f.x);
        let c01 = lerp(c001, c101, f.x);
        let c11 = lerp(c011, c111, f.x);
        let c0 = lerp(c00, c10, f.y);
        let c1 = lerp(c01, c11, f.y);
        let v = lerp(c0, c1, f.z);
        let dx = lerp(
            lerp(c100 - c000, c110 - c010, f.y),
            lerp(c101 - c001, c111 - c011, f.y),
            f.z,
        );
        let dy = lerp(
            lerp(c010 - c000, c110 - c100, f.x),
            lerp(c011 - c001, c111 - c101, f.x),
            f.z,
        );
        let dz = lerp(
            lerp(c001 - c000, c101 - c100, f.x),
            lerp(c011 - c010, c111 - c110, f.x),
            f.y,
        );
        Some((v, Vec3::new(dx, dy, dz) / self.cell))
    }
}
