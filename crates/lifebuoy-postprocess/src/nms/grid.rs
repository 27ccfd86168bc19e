//! A multi-level uniform grid over one bucket's boxes, answering "which boxes can overlap this
//! one with positive area?" without scanning them all.
//!
//! Every suppression rule of this crate needs a positive-area overlap (`IoU > 0`): with a
//! threshold `t >= 0`, `IoU > t` and `IoU - term > t` (`term >= 0`) both imply it, and the soft
//! decays are 1 for `IoU = 0`. So a query may return any superset of the overlapping boxes and
//! the result is exactly that of the all-pairs scan (a property test checks it).
//!
//! Each box goes to the level whose cell size `s0 * 2^L` is at least its larger side, in the
//! cell of its *min corner*. A box `j` overlapping box `i` has `xmin_j < xmax_i` and
//! `xmin_j > xmin_i - w_j >= xmin_i - max_w(L)`, so per level the query is the cell rectangle
//! covering `[xmin_i - max_w(L), xmax_i] x [ymin_i - max_h(L), ymax_i]`; the cell index is a
//! monotonic function of the coordinate, so no rounding can lose a box (a small relative margin
//! covers the rounding of the bound itself). Cells are stored as one CSR array (counting sort),
//! each query row being one contiguous slice.
//!
//! The level-0 cell size `s0 = max(sqrt(A / m), max(ex, ey) / m)` (`A = ex * ey` the extent of
//! the min corners, `m` boxes) bounds the level-0 grid at `3m + 1` cells, so memory is `O(m)`.

use alloc::vec::Vec;

use crate::bbox::Geom;

/// Below this many boxes a plain scan is cheaper than building the grid.
const SCAN_MAX: usize = 48;

#[derive(Clone, Copy, Debug)]
struct Level {
    /// `L`: the cell size is `s0 * 2^L`.
    exp: i32,
    /// `1 / cell size`.
    inv: f64,
    ncx: usize,
    ncy: usize,
    /// Index of this level's first cell in `offsets`.
    base: usize,
    /// Largest width / height of the level's boxes.
    max_w: f64,
    max_h: f64,
}

/// Reusable spatial index (all buffers are kept between builds).
#[derive(Debug, Default)]
pub(crate) struct Grid {
    /// `None`: scan everything (small bucket); `Some(len)`: grid built.
    built: bool,
    len: usize,
    ox: f64,
    oy: f64,
    levels: Vec<Level>,
    /// CSR: cell `k` holds `items[offsets[k]..offsets[k + 1]]`.
    offsets: Vec<u32>,
    items: Vec<u32>,
    /// Per box: its level index, then its global cell id.
    cell_of: Vec<usize>,
}

#[inline]
fn cell(v: f64, origin: f64, inv: f64, n: usize) -> usize {
    let c = libm::floor((v - origin) * inv);
    if c >= 0.0 {
        // `as` saturates; `min` keeps it on the grid.
        (c as usize).min(n - 1)
    } else {
        0
    }
}

/// Smallest `L >= 0` with `s0 * 2^L >= size`.
fn level_exponent(size: f64, s0: f64) -> i32 {
    if size <= s0 {
        return 0;
    }
    let mut e = libm::ceil(libm::log2(size / s0)).clamp(0.0, 2000.0) as i32;
    while e < 2000 && libm::ldexp(s0, e) < size {
        e += 1;
    }
    while e > 0 && libm::ldexp(s0, e - 1) >= size {
        e -= 1;
    }
    e
}

impl Grid {
    /// Indexes `geoms` (positions `0..geoms.len()`).
    pub(crate) fn build(&mut self, geoms: &[Geom]) {
        let m = geoms.len();
        self.len = m;
        self.built = false;
        if m <= SCAN_MAX {
            return;
        }
        let (mut x0, mut y0, mut x1, mut y1) = (f64::MAX, f64::MAX, f64::MIN, f64::MIN);
        for g in geoms {
            let (x, y) = (f64::from(g.x0), f64::from(g.y0));
            x0 = x0.min(x);
            y0 = y0.min(y);
            x1 = x1.max(x);
            y1 = y1.max(y);
        }
        let (ex, ey) = ((x1 - x0).max(0.0), (y1 - y0).max(0.0));
        let mf = m as f64;
        let mut s0 = libm::sqrt(ex * ey / mf).max(ex.max(ey) / mf);
        if !(s0 > 0.0 && s0.is_finite()) {
            s0 = 1.0;
        }
        self.ox = x0;
        self.oy = y0;

        // Levels and their largest boxes.
        self.levels.clear();
        self.cell_of.clear();
        for g in geoms {
            let w = f64::from(g.x1) - f64::from(g.x0);
            let h = f64::from(g.y1) - f64::from(g.y0);
            let exp = level_exponent(w.max(h), s0);
            let li = match self.levels.iter().position(|l| l.exp == exp) {
                Some(li) => li,
                None => {
                    let size = libm::ldexp(s0, exp);
                    let inv = 1.0 / size;
                    self.levels.push(Level {
                        exp,
                        inv,
                        ncx: cell(x1, x0, inv, usize::MAX) + 1,
                        ncy: cell(y1, y0, inv, usize::MAX) + 1,
                        base: 0,
                        max_w: 0.0,
                        max_h: 0.0,
                    });
                    self.levels.len() - 1
                }
            };
            if let Some(l) = self.levels.get_mut(li) {
                l.max_w = l.max_w.max(w);
                l.max_h = l.max_h.max(h);
            }
            self.cell_of.push(li);
        }
        let mut total = 0usize;
        for l in &mut self.levels {
            l.base = total;
            total = total.saturating_add(l.ncx.saturating_mul(l.ncy));
        }
        // Positions and offsets are u32; beyond that (or an absurd grid) just scan.
        if total >= u32::MAX as usize || m >= u32::MAX as usize || total > 8 * m + 64 {
            return;
        }

        // Global cell id of every box, and the per-cell counts.
        self.offsets.clear();
        self.offsets.resize(total + 1, 0);
        for (g, slot) in geoms.iter().zip(self.cell_of.iter_mut()) {
            let Some(l) = self.levels.get(*slot) else {
                return;
            };
            let cx = cell(f64::from(g.x0), x0, l.inv, l.ncx);
            let cy = cell(f64::from(g.y0), y0, l.inv, l.ncy);
            let id = l.base + cy * l.ncx + cx;
            *slot = id;
            if let Some(c) = self.offsets.get_mut(id) {
                *c += 1;
            }
        }
        // Inclusive prefix sums: offsets[k] = end of cell k; the reverse fill then moves each to
        // its start, leaving offsets[total] = m as the sentinel.
        let mut acc = 0u32;
        for c in &mut self.offsets {
            acc += *c;
            *c = acc;
        }
        self.items.clear();
        self.items.resize(m, 0);
        for (pos, &id) in self.cell_of.iter().enumerate().rev() {
            if let Some(end) = self.offsets.get_mut(id) {
                *end -= 1;
                if let Some(it) = self.items.get_mut(*end as usize) {
                    *it = pos as u32;
                }
            }
        }
        self.built = true;
    }

    /// Calls `visit` with every position whose box may overlap `g` with positive area (a
    /// superset: also `g`'s own position, far boxes of the same cells, processed boxes).
    #[inline]
    pub(crate) fn for_each_near(&self, g: &Geom, mut visit: impl FnMut(usize)) {
        if !self.built {
            (0..self.len).for_each(visit);
            return;
        }
        let (gx0, gy0) = (f64::from(g.x0), f64::from(g.y0));
        let (gx1, gy1) = (f64::from(g.x1), f64::from(g.y1));
        for l in &self.levels {
            // `xmin_j > xmin_i - w_j >= xmin_i - max_w`, with a margin for the rounding of this
            // subtraction and of the f64 widths.
            let lo_x = gx0 - l.max_w * (1.0 + 1e-9) - (gx0.abs() + l.max_w) * 1e-12;
            let lo_y = gy0 - l.max_h * (1.0 + 1e-9) - (gy0.abs() + l.max_h) * 1e-12;
            let cx0 = cell(lo_x, self.ox, l.inv, l.ncx);
            let cx1 = cell(gx1, self.ox, l.inv, l.ncx);
            let cy0 = cell(lo_y, self.oy, l.inv, l.ncy);
            let cy1 = cell(gy1, self.oy, l.inv, l.ncy);
            for cy in cy0..=cy1 {
                let row = l.base + cy * l.ncx;
                let (Some(&start), Some(&end)) =
                    (self.offsets.get(row + cx0), self.offsets.get(row + cx1 + 1))
                else {
                    continue;
                };
                if let Some(items) = self.items.get(start as usize..end as usize) {
                    for &p in items {
                        visit(p as usize);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bbox::BBox;

    /// Deterministic xorshift for the tests.
    fn rng(state: &mut u64) -> f32 {
        *state ^= *state << 13;
        *state ^= *state >> 7;
        *state ^= *state << 17;
        (*state >> 40) as f32 / (1u64 << 24) as f32
    }

    fn overlaps(a: &Geom, b: &Geom) -> bool {
        a.x1.min(b.x1) > a.x0.max(b.x0) && a.y1.min(b.y1) > a.y0.max(b.y0)
    }

    fn check(geoms: &[Geom]) {
        let mut grid = Grid::default();
        grid.build(geoms);
        for (i, g) in geoms.iter().enumerate() {
            let mut seen = alloc::vec![false; geoms.len()];
            grid.for_each_near(g, |p| seen[p] = true);
            for (j, h) in geoms.iter().enumerate() {
                if overlaps(g, h) {
                    assert!(seen[j], "box {i} {g:?} missed overlapping box {j} {h:?}");
                }
            }
        }
    }

    #[test]
    fn finds_every_overlap_across_scales() {
        let mut s = 0x9e37_79b9_7f4a_7c15;
        for &(n, extent, max_size) in &[
            (40usize, 100.0f32, 30.0f32),
            (300, 1000.0, 40.0),
            (300, 1000.0, 900.0),
            (500, 1.0, 0.05),
            (200, 1e12, 1e11),
            (200, 1e-6, 1e-7),
        ] {
            let geoms: Vec<Geom> = (0..n)
                .map(|_| {
                    let x = rng(&mut s) * extent;
                    let y = rng(&mut s) * extent * 0.5;
                    let w = rng(&mut s) * rng(&mut s) * max_size;
                    let h = rng(&mut s) * max_size;
                    Geom::new(&BBox::new(x, y, x + w, y + h))
                })
                .collect();
            check(&geoms);
        }
    }

    #[test]
    fn degenerate_layouts() {
        // All boxes identical; all zero-size; one huge box among tiny ones; a thin line.
        let same: Vec<Geom> = (0..100)
            .map(|_| Geom::new(&BBox::new(5.0, 5.0, 6.0, 6.0)))
            .collect();
        check(&same);
        let points: Vec<Geom> = (0..100)
            .map(|i| Geom::new(&BBox::new(i as f32, 0.0, i as f32, 0.0)))
            .collect();
        check(&points);
        let mut mixed: Vec<Geom> = (0..100)
            .map(|i| {
                let x = (i % 10) as f32 * 10.0;
                let y = (i / 10) as f32 * 10.0;
                Geom::new(&BBox::new(x, y, x + 2.0, y + 2.0))
            })
            .collect();
        mixed.push(Geom::new(&BBox::new(-1e6, -1e6, 1e6, 1e6)));
        check(&mixed);
        let line: Vec<Geom> = (0..100)
            .map(|i| Geom::new(&BBox::new(i as f32 * 3.0, 0.0, i as f32 * 3.0 + 5.0, 1.0)))
            .collect();
        check(&line);
        let m = BBox::MAX_ABS_COORD;
        let extreme: Vec<Geom> = (0..60)
            .map(|i| {
                let x = -m + (i as f32) * (m / 30.0);
                Geom::new(&BBox::new(x, -m, (x + m / 20.0).min(m), m))
            })
            .collect();
        check(&extreme);
    }
}
