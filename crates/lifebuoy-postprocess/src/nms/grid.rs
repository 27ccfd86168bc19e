//! A multi-level uniform grid over one bucket's boxes, answering "which pending boxes overlap
//! this one with positive area?" without scanning them all.
//!
//! Every suppression rule of this crate needs a positive-area overlap (`IoU > 0`): with a
//! threshold `t >= 0`, `IoU > t` and `IoU - term > t` (`term >= 0`) both imply it, and the soft
//! decays are 1 for `IoU = 0`. So visiting exactly the overlapping boxes gives the result of the
//! all-pairs scan (a property test checks it against a naive implementation).
//!
//! Each box goes to the level whose cell size `s0 * 4^L` exceeds its larger side, in the
//! cell of its *min corner*. A box `j` overlapping box `i` has `xmin_j < xmax_i` and
//! `xmin_j > xmin_i - w_j >= xmin_i - max_w(L)`, so per level the query is the cell rectangle
//! covering `[xmin_i - max_w(L), xmax_i] x [ymin_i - max_h(L), ymax_i]`; the cell index is a
//! monotonic function of the coordinate, so no rounding can lose a box (a small relative margin
//! covers the rounding of the bound itself). Cells are one CSR array (counting sort) whose slots
//! hold the boxes themselves, so a query scans contiguous memory, one slice per cell row, and
//! tests the exact overlap inline before calling back.
//!
//! The level-0 cell size `s0 = 2 max(sqrt(A / m), max(ex, ey) / m)` (`A = ex * ey` the extent
//! of the min corners, `m` boxes) bounds the level-0 grid at `5m/4 + 1` cells, so memory is
//! `O(m)`.
//! Small buckets get a single cell (a plain scan).
//!
//! The index only holds boxes still *pending*: kept and suppressed boxes are marked dead,
//! queries skip them, and a level whose live boxes fall below half of what it indexes is
//! compacted before its next query. So the boxes of a suppressed cluster are not scanned again
//! by every later query, and each removal costs `O(1)` amortised.

use alloc::vec::Vec;

use crate::bbox::Geom;

/// Up to this many boxes the grid is one cell: a plain scan is cheaper.
const SCAN_MAX: usize = 48;
/// A level is compacted when fewer than half of its indexed boxes are alive, once it has this
/// many.
const COMPACT_MIN: usize = 16;
/// Slot position of a removed box.
const DEAD: u32 = u32::MAX;

#[derive(Clone, Copy, Debug)]
struct Level {
    /// `1 / cell size` (the cell size is `s0 * 2^L` for level exponent `L`) (0 for the single-cell grid: every coordinate maps to cell 0).
    inv: f64,
    ncx: usize,
    ncy: usize,
    /// Index of this level's first cell in `offsets` (each level has `ncx * ncy + 1` entries:
    /// its cells and its own end sentinel).
    base: usize,
    /// Start of this level's region of `slots`.
    slot_base: usize,
    /// Boxes in the level's region (alive or not) and boxes still alive.
    indexed: usize,
    live: usize,
    /// Largest and smallest width / height of the level's boxes (the single-cell grid
    /// leaves them 0: its one cell is scanned whatever the query).
    max_w: f64,
    max_h: f64,
    min_w: f64,
    min_h: f64,
}

impl Level {
    fn new(inv: f64, ncx: usize, ncy: usize) -> Self {
        Self {
            inv,
            ncx,
            ncy,
            base: 0,
            slot_base: 0,
            indexed: 0,
            live: 0,
            max_w: 0.0,
            max_h: 0.0,
            min_w: 0.0,
            min_h: 0.0,
        }
    }

    /// Whether no box of this level can have an IoU above `min_iou` with a `w x h` box,
    /// judged by the sides alone: `IoU > t` needs `t w < w_j < w / t` (the overlap is at
    /// most `w_j` wide and must exceed `t w`, as `I > t U >= t w h` and the overlap's height
    /// is at most `h`; symmetrically with the roles swapped), and the same for heights.
    /// `tp` is the pruning threshold (see [`pruning_threshold`]).
    #[inline]
    fn too_different(&self, tp: f64, w: f64, h: f64) -> bool {
        self.inv > 0.0
            && (self.max_w <= tp * w
                || self.max_h <= tp * h
                || self.min_w * tp >= w
                || self.min_h * tp >= h)
    }
}

/// Count and extreme sides of the boxes of one level exponent.
#[derive(Clone, Copy)]
struct Extremes {
    count: usize,
    max_w: f64,
    max_h: f64,
    min_w: f64,
    min_h: f64,
}

impl Extremes {
    const NONE: Self = Self {
        count: 0,
        max_w: 0.0,
        max_h: 0.0,
        min_w: f64::INFINITY,
        min_h: f64::INFINITY,
    };

    /// Plain comparisons (one `maxsd` / `minsd` each) instead of `f64::max`'s NaN handling;
    /// they ignore a NaN side just as `f64::max` does (and sides are never NaN here).
    #[inline]
    fn add(&mut self, w: f64, h: f64) {
        self.count += 1;
        self.max_w = if w > self.max_w { w } else { self.max_w };
        self.max_h = if h > self.max_h { h } else { self.max_h };
        self.min_w = if w < self.min_w { w } else { self.min_w };
        self.min_h = if h < self.min_h { h } else { self.min_h };
    }

    fn merge(self, o: &Self) -> Self {
        Self {
            count: self.count + o.count,
            max_w: self.max_w.max(o.max_w),
            max_h: self.max_h.max(o.max_h),
            min_w: self.min_w.min(o.min_w),
            min_h: self.min_h.min(o.min_h),
        }
    }
}

/// Below this IoU threshold the query does not prune by IoU (only by positive overlap).
const PRUNE_MIN_IOU: f32 = 1e-2;

/// The threshold the query prunes with, a little below the criterion's: the IoU a criterion
/// computes in f32 may exceed the exact IoU of the same boxes by a few ulps, and the bounds
/// are evaluated in f64. `1 - 2^-8` leaves a relative slack far above both errors (for the
/// smallest box f32 can place at a coordinate, the f64 bound's error is ~1e-9 of `t`).
#[inline]
fn pruning_threshold(min_iou: f32) -> f64 {
    if min_iou >= PRUNE_MIN_IOU {
        f64::from(min_iou.min(1.0)) * (1.0 - 1.0 / 256.0)
    } else {
        0.0
    }
}

/// `v` rounded to an f32 at or above it.
#[inline]
fn f32_at_or_above(v: f64) -> f32 {
    let f = v as f32;
    if f64::from(f) < v { f.next_up() } else { f }
}

/// `v` rounded to an f32 at or below it.
#[inline]
fn f32_at_or_below(v: f64) -> f32 {
    let f = v as f32;
    if f64::from(f) > v { f.next_down() } else { f }
}

/// The query rectangle of [`Grid::for_each_overlapping`]: a box overlaps it with positive area
/// iff `x0 < qx1`, `y0 < qy1`, `x1 > qx0` and `y1 > qy0` (false for NaN, as in `Geom::iou`),
/// i.e. iff the lanes `[x0, y0, -x1, -y1]` of its [`Slot`] are all below
/// `[qx1, qy1, -qx0, -qy0]` (negation is exact, and keeps NaN NaN).
#[derive(Clone, Copy)]
struct Window {
    #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
    bound: core::arch::x86_64::__m128,
    #[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
    bound: [f32; 4],
}

#[allow(unsafe_code)]
impl Window {
    #[inline]
    fn new(qx0: f32, qy0: f32, qx1: f32, qy1: f32) -> Self {
        #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
        {
            // SAFETY: SSE2 is enabled for this build (the cfg above); no memory is accessed.
            unsafe {
                Self {
                    bound: core::arch::x86_64::_mm_setr_ps(qx1, qy1, -qx0, -qy0),
                }
            }
        }
        #[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
        {
            Self {
                bound: [qx1, qy1, -qx0, -qy0],
            }
        }
    }

    /// Whether `o` overlaps the window with positive area (SSE2, part of every x86-64 CPU:
    /// one load and one comparison instead of four scalar ones).
    #[inline(always)]
    fn overlaps(&self, o: &Slot) -> bool {
        #[cfg(all(target_arch = "x86_64", target_feature = "sse2"))]
        {
            use core::arch::x86_64::{_mm_cmplt_ps, _mm_movemask_ps, _mm_setr_ps};
            // SAFETY: SSE2 is enabled for this build (the cfg above); the box is read by
            // value, no memory is accessed through a pointer.
            unsafe {
                let v = _mm_setr_ps(o.x0, o.y0, o.neg_x1, o.neg_y1);
                _mm_movemask_ps(_mm_cmplt_ps(v, self.bound)) == 0b1111
            }
        }
        #[cfg(not(all(target_arch = "x86_64", target_feature = "sse2")))]
        {
            let [bx0, by0, bx1, by1] = self.bound;
            (o.x0 < bx0) & (o.y0 < by0) & (o.neg_x1 < bx1) & (o.neg_y1 < by1)
        }
    }
}

/// A box in its cell: its min corner and its negated max corner, inline, so that a query's scan
/// reads 16 bytes per box (one aligned vector) and compares them in one instruction (see
/// [`Window`]). A removed box's `x0` is NaN, which fails every overlap test, so the scan needs
/// no liveness check; its bucket position is in [`Grid::slot_pos`].
#[derive(Clone, Copy, Debug, Default)]
#[repr(C, align(16))]
struct Slot {
    x0: f32,
    y0: f32,
    neg_x1: f32,
    neg_y1: f32,
}

impl Slot {
    #[inline]
    fn new(g: &Geom) -> Self {
        Self {
            x0: g.x0,
            y0: g.y0,
            neg_x1: -g.x1,
            neg_y1: -g.y1,
        }
    }
}

/// Reusable spatial index of the pending boxes; all buffers are kept between builds.
#[derive(Debug, Default)]
pub(crate) struct Grid {
    ox: f64,
    oy: f64,
    levels: Vec<Level>,
    /// CSR: cell `k` holds `slots[offsets[k]..offsets[k + 1]]`.
    offsets: Vec<u32>,
    slots: Vec<Slot>,
    /// Per slot: the bucket position of its box (`DEAD` once removed).
    slot_pos: Vec<u32>,
    /// Per position: its slot, its level, its cell (index in `offsets`).
    slot_of: Vec<u32>,
    level_of: Vec<u32>,
    cell_of: Vec<usize>,
    tmp: Vec<(Slot, u32)>,
    /// Per-row scratch of [`Grid::for_each_overlapping`] (as long as the largest bucket).
    hits: Vec<u32>,
}

/// Cell index of coordinate `v`: `floor((v - origin) / size)` clamped to `0..n`; monotonic
/// in `v`, which is all the query needs.
#[inline]
fn cell(v: f64, origin: f64, inv: f64, n: usize) -> usize {
    let c = (v - origin) * inv;
    // Truncation is floor for c >= 0; `as u32` saturates (negatives and NaN to 0, and it is
    // cheaper than a conversion to u64); `min` keeps it on the grid (grids have fewer than
    // `u32::MAX` cells, see `plan_levels`).
    (c as u32 as usize).min(n.saturating_sub(1))
}

/// `2^e` for `e` in the normal range (clamped to it).
#[inline]
fn pow2(e: i32) -> f64 {
    f64::from_bits(((e.clamp(-1022, 1023) + 1023) as u64) << 52)
}

/// Largest level exponent: cells of `s0 * 4^63` are far beyond any real extent.
const MAX_EXP: usize = 63;

/// The level of a box whose larger side is `r` cell sizes of level 0: the smallest `L` with
/// `4^L > r` (so the level's cell, `s0 * 4^L`, is larger than the box; factor-4 levels measured
/// faster than factor 2, fewer levels per query outweighing the looser margins), 0 for
/// `r <= 1`, at most `MAX_EXP`. Only efficiency depends on it: the query margins use each
/// level's actual largest box.
#[inline]
fn level_exponent(r: f64) -> usize {
    if !(r > 1.0) {
        return 0;
    }
    let floor_log2 = ((r.to_bits() >> 52) & 0x7ff) as usize - 1023;
    (floor_log2 / 2 + 1).min(MAX_EXP)
}

impl Grid {
    /// Indexes `geoms` (positions `0..geoms.len()`, fewer than `u32::MAX`), all pending.
    pub(crate) fn build(&mut self, geoms: &[Geom]) {
        let m = geoms.len();
        if !(m > SCAN_MAX && self.plan_levels(geoms)) {
            self.single_cell(m);
        }
        // One counting sort by cell id over all levels (each level's cells are contiguous and
        // end with an empty sentinel cell, so level regions follow each other; the planning
        // counted the boxes per cell): inclusive prefix sums, then a reverse fill that leaves
        // every offset at its cell's start and positions ascending within a cell.
        let mut acc = 0u32;
        for c in &mut self.offsets {
            acc += *c;
            *c = acc;
        }
        self.slots.clear();
        self.slots.resize(m, Slot::default());
        self.slot_pos.clear();
        self.slot_pos.resize(m, DEAD);
        self.slot_of.clear();
        self.slot_of.resize(m, 0);
        if self.hits.len() < m {
            self.hits.resize(m, 0);
        }
        for (pos, (g, &id)) in geoms.iter().zip(&self.cell_of).enumerate().rev() {
            let Some(end) = self.offsets.get_mut(id) else {
                continue;
            };
            *end -= 1;
            if let (Some(s), Some(p)) = (
                self.slots.get_mut(*end as usize),
                self.slot_pos.get_mut(*end as usize),
            ) {
                *s = Slot::new(g);
                *p = pos as u32;
            }
            if let Some(so) = self.slot_of.get_mut(pos) {
                *so = *end;
            }
        }
        for l in &mut self.levels {
            l.slot_base = self.offsets.get(l.base).map_or(0, |&o| o as usize);
        }
    }

    /// The whole bucket in one cell.
    fn single_cell(&mut self, m: usize) {
        self.ox = 0.0;
        self.oy = 0.0;
        self.levels.clear();
        let mut l = Level::new(0.0, 1, 1);
        l.indexed = m;
        l.live = m;
        self.levels.push(l);
        self.level_of.clear();
        self.level_of.resize(m, 0);
        self.cell_of.clear();
        self.cell_of.resize(m, 0);
        self.offsets.clear();
        self.offsets.resize(2, 0);
        if let Some(c) = self.offsets.first_mut() {
            *c = m as u32;
        }
    }

    /// Chooses the levels, files every box in its level and cell (`level_of`, `cell_of`) and
    /// counts the boxes per cell (`offsets`); `false` when the grid would be too large (then:
    /// one cell).
    fn plan_levels(&mut self, geoms: &[Geom]) -> bool {
        let m = geoms.len();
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
        // Twice the cell size that would give one box per cell: scanning a slot is cheaper than
        // visiting a row, and this measured fastest (1x-4x tried).
        let mut s0 = 2.0 * libm::sqrt(ex * ey / mf).max(ex.max(ey) / mf);
        if !(s0 > 0.0 && s0.is_finite()) {
            s0 = 1.0;
        }
        self.ox = x0;
        self.oy = y0;
        // Level exponent of every box (clamped to `MAX_EXP`: the level's margins use its
        // actual largest box, so a clamped box is still found), and per-exponent extremes.
        let inv_s0 = 1.0 / s0;
        // Every exponent's cell size and grid shape (those of the levels to be: a box's cell
        // within its level is found in the same pass as its level).
        let mut shape = [(0f64, 1usize, 1usize); MAX_EXP + 1];
        for (e, sh) in shape.iter_mut().enumerate() {
            let inv = 1.0 / (s0 * pow2(2 * e as i32));
            let ncx = cell(x1, x0, inv, usize::MAX).saturating_add(1);
            let ncy = cell(y1, y0, inv, usize::MAX).saturating_add(1);
            *sh = (inv, ncx, ncy);
        }
        // Four independent sets of accumulators (box `k` updates set `k % 4`), so that runs of
        // boxes on one level do not chain each update on the previous one's store.
        let mut lanes = [[Extremes::NONE; MAX_EXP + 1]; 4];
        self.level_of.clear();
        self.cell_of.clear();
        for (k, g) in geoms.iter().enumerate() {
            let w = f64::from(g.x1) - f64::from(g.x0);
            let h = f64::from(g.y1) - f64::from(g.y0);
            let e = level_exponent(w.max(h) * inv_s0);
            if let Some(x) = lanes.get_mut(k % 4).and_then(|lane| lane.get_mut(e)) {
                x.add(w, h);
            }
            // The cell within the level (wrapping: only a grid that passes the size check
            // below is used, and on it no product overflows).
            let local = shape.get(e).map_or(0, |&(inv, ncx, ncy)| {
                let cx = cell(f64::from(g.x0), x0, inv, ncx);
                let cy = cell(f64::from(g.y0), y0, inv, ncy);
                cy.wrapping_mul(ncx).wrapping_add(cx)
            });
            self.level_of.push(e as u32);
            self.cell_of.push(local);
        }
        // Non-empty exponents become the levels; `level_of` is remapped to level indices and
        // `cell_of` to cell ids over all levels.
        let mut level_at = [0u32; MAX_EXP + 1];
        let mut exponent_of = [0usize; MAX_EXP + 1];
        self.levels.clear();
        for e in 0..=MAX_EXP {
            let x = lanes
                .iter()
                .filter_map(|lane| lane.get(e))
                .fold(Extremes::NONE, |a, b| a.merge(b));
            if x.count == 0 {
                continue;
            }
            let Some(&(inv, ncx, ncy)) = shape.get(e) else {
                continue;
            };
            let mut l = Level::new(inv, ncx, ncy);
            l.indexed = x.count;
            l.live = x.count;
            l.max_w = x.max_w;
            l.max_h = x.max_h;
            l.min_w = x.min_w;
            l.min_h = x.min_h;
            if let (Some(a), Some(x)) =
                (level_at.get_mut(e), exponent_of.get_mut(self.levels.len()))
            {
                *a = self.levels.len() as u32;
                *x = e;
            }
            self.levels.push(l);
        }
        let mut cells = 0usize;
        let mut base_at = [0usize; MAX_EXP + 1];
        for (l, &e) in self.levels.iter_mut().zip(&exponent_of) {
            l.base = cells;
            if let Some(b) = base_at.get_mut(e) {
                *b = cells;
            }
            cells = cells.saturating_add(l.ncx.saturating_mul(l.ncy).saturating_add(1));
        }
        // The level-0 grid has at most 5m/4 + 1 cells and each further level about a sixteenth of
        // the previous plus a row and a column: beyond a generous bound (or u32 offsets),
        // something is degenerate and a scan is the safe choice.
        if cells >= u32::MAX as usize || cells > 8 * m + 4 * self.levels.len() + 64 {
            return false;
        }
        self.offsets.clear();
        self.offsets.resize(cells, 0);
        for (li, id) in self.level_of.iter_mut().zip(&mut self.cell_of) {
            let e = *li as usize;
            *li = level_at.get(e).copied().unwrap_or(0);
            *id = id.wrapping_add(base_at.get(e).copied().unwrap_or(0));
            if let Some(c) = self.offsets.get_mut(*id) {
                *c += 1;
            }
        }
        true
    }

    /// Counting-sorts level `li`'s live boxes into its cells, at the start of its region.
    fn rebuild(&mut self, li: usize) {
        let Some(l) = self.levels.get(li).copied() else {
            return;
        };
        let cells = l.ncx * l.ncy;
        self.tmp.clear();
        let region = l.slot_base..l.slot_base + l.indexed;
        if let (Some(slots), Some(pos)) =
            (self.slots.get(region.clone()), self.slot_pos.get(region))
        {
            self.tmp.extend(
                slots
                    .iter()
                    .copied()
                    .zip(pos.iter().copied())
                    .filter(|&(_, p)| p != DEAD),
            );
        }
        let Some(offsets) = self.offsets.get_mut(l.base..=l.base + cells) else {
            return;
        };
        offsets.fill(0);
        let cell_of = &self.cell_of;
        let local = |p: u32| cell_of.get(p as usize).map(|&id| id - l.base);
        for &(_, p) in &self.tmp {
            if let Some(c) = local(p).and_then(|k| offsets.get_mut(k)) {
                *c += 1;
            }
        }
        // Inclusive prefix sums (end of each cell, the sentinel = end of the live boxes); the
        // reverse fill then moves each entry to its cell's start and keeps positions ascending
        // within a cell.
        let mut acc = l.slot_base as u32;
        for c in offsets.iter_mut() {
            acc += *c;
            *c = acc;
        }
        for &(s, p) in self.tmp.iter().rev() {
            let Some(end) = local(p).and_then(|k| offsets.get_mut(k)) else {
                continue;
            };
            *end -= 1;
            if let (Some(slot), Some(sp)) = (
                self.slots.get_mut(*end as usize),
                self.slot_pos.get_mut(*end as usize),
            ) {
                *slot = s;
                *sp = p;
            }
            if let Some(so) = self.slot_of.get_mut(p as usize) {
                *so = *end;
            }
        }
        if let Some(l) = self.levels.get_mut(li) {
            l.indexed = self.tmp.len();
            l.live = self.tmp.len();
        }
    }

    /// Removes `pos` from the index (it was kept or suppressed).
    #[inline]
    pub(crate) fn remove(&mut self, pos: usize) {
        let Some(&k) = self.slot_of.get(pos) else {
            return;
        };
        if let (Some(s), Some(p)) = (
            self.slots.get_mut(k as usize),
            self.slot_pos.get_mut(k as usize),
        ) && *p as usize == pos
        {
            *p = DEAD;
            s.x0 = f32::NAN;
            let li = self.level_of.get(pos).copied().unwrap_or(u32::MAX) as usize;
            if let Some(l) = self.levels.get_mut(li) {
                l.live -= 1;
            }
        }
    }

    /// Calls `visit(pos, &geoms[pos])` for the pending boxes that overlap `g` with positive area
    /// (`geoms`: the boxes the grid was built from);
    /// `visit` returns `true` to remove it. With `min_iou > 0` (the caller only needs boxes
    /// whose IoU with `g` exceeds it), boxes that cannot reach it may be left out: every box
    /// with `IoU > min_iou` is still visited, and nothing that does not overlap.
    #[inline]
    pub(crate) fn for_each_overlapping(
        &mut self,
        geoms: &[Geom],
        g: &Geom,
        min_iou: f32,
        mut visit: impl FnMut(usize, &Geom) -> bool,
    ) {
        for li in 0..self.levels.len() {
            if self
                .levels
                .get(li)
                .is_some_and(|l| l.indexed >= COMPACT_MIN && 3 * l.live < l.indexed)
            {
                self.rebuild(li);
            }
        }
        let (gx0, gy0) = (f64::from(g.x0), f64::from(g.y0));
        let (gx1, gy1) = (f64::from(g.x1), f64::from(g.y1));
        // `IoU > t` needs an overlap wider than `t w` and taller than `t h` (see
        // `Level::too_different`), so a box's min corner lies in `(x0 + t w - w_j, x1 - t w)`
        // and its max corner beyond `x0 + t w` (likewise in y): the query and the slot test
        // shrink by `tp w` on each side (`tp = 0`: plain positive overlap).
        let tp = pruning_threshold(min_iou);
        let (w, h) = (gx1 - gx0, gy1 - gy0);
        let (sx, sy) = (tp * w, tp * h);
        let (qx0, qx1) = (f32_at_or_below(gx0 + sx), f32_at_or_above(gx1 - sx));
        let (qy0, qy1) = (f32_at_or_below(gy0 + sy), f32_at_or_above(gy1 - sy));
        let window = Window::new(qx0, qy0, qx1, qy1);
        let Grid {
            ox,
            oy,
            levels,
            offsets,
            slots,
            slot_pos,
            hits,
            ..
        } = self;
        for l in levels.iter_mut() {
            if l.live == 0 || (tp > 0.0 && l.too_different(tp, w, h)) {
                continue;
            }
            // `xmin_j > xmin_i + tp w - w_j >= xmin_i + tp w - max_w`, with a margin for the
            // rounding of this sum and of the f64 widths. (The single-cell grid maps
            // everything to cell 0 whatever the bounds.)
            let lo_x = gx0 + sx - l.max_w * (1.0 + 1e-9) - (gx0.abs() + l.max_w + w) * 1e-12;
            let lo_y = gy0 + sy - l.max_h * (1.0 + 1e-9) - (gy0.abs() + l.max_h + h) * 1e-12;
            let cx0 = cell(lo_x, *ox, l.inv, l.ncx);
            let cx1 = cell(f64::from(qx1), *ox, l.inv, l.ncx);
            let cy0 = cell(lo_y, *oy, l.inv, l.ncy);
            let cy1 = cell(f64::from(qy1), *oy, l.inv, l.ncy);
            let mut removed = 0usize;
            for cy in cy0..=cy1 {
                let row = l.base + cy * l.ncx;
                let (Some(&start), Some(&end)) =
                    (offsets.get(row + cx0), offsets.get(row + cx1 + 1))
                else {
                    continue;
                };
                let (start, end) = (start as usize, end as usize);
                let (Some(row_slots), Some(hits)) =
                    (slots.get(start..end), hits.get_mut(..end - start))
                else {
                    continue;
                };
                // Branch-free first pass: the positive-area overlap test (exactly the
                // intersection test of `Geom::iou` when `tp = 0`, the shrunk one otherwise)
                // of the live slots, compacted into `hits`;
                // only the hits reach `visit`. This keeps the mostly-unpredictable test out
                // of the branch predictor.
                let mut n = 0usize;
                for (k, s) in row_slots.iter().enumerate() {
                    let hit = window.overlaps(s);
                    if let Some(h) = hits.get_mut(n) {
                        *h = k as u32;
                    }
                    n += usize::from(hit);
                }
                for &k in hits.iter().take(n) {
                    let at = start + k as usize;
                    let Some(p) = slot_pos.get_mut(at) else {
                        continue;
                    };
                    if let Some(o) = geoms.get(*p as usize)
                        && visit(*p as usize, o)
                    {
                        *p = DEAD;
                        if let Some(s) = slots.get_mut(at) {
                            s.x0 = f32::NAN;
                        }
                        removed += 1;
                    }
                }
            }
            l.live -= removed;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::bbox::BBox;

    fn overlaps(a: &Geom, b: &Geom) -> bool {
        a.x1.min(b.x1) > a.x0.max(b.x0) && a.y1.min(b.y1) > a.y0.max(b.y0)
    }

    /// The window test (SSE2 on x86-64) equals the four scalar comparisons, for touching,
    /// equal, signed-zero, infinite and NaN coordinates too.
    #[test]
    fn window_test_equals_the_scalar_comparisons() {
        let values = [
            f32::NEG_INFINITY,
            -1.5,
            -0.0,
            0.0,
            1e-40,
            0.5,
            1.0,
            f32::INFINITY,
            f32::NAN,
        ];
        let mut rng = crate::test_util::XorShift(0x1234_5678_9abc_def1);
        let mut pick = || values[(rng.next_u64() % values.len() as u64) as usize];
        for _ in 0..50_000 {
            let (qx0, qy0, qx1, qy1) = (pick(), pick(), pick(), pick());
            let (x0, y0, x1, y1) = (pick(), pick(), pick(), pick());
            let o = Slot::new(&Geom {
                x0,
                y0,
                x1,
                y1,
                area: 0.0,
                cx: 0.0,
                cy: 0.0,
            });
            let want = (x0 < qx1) & (y0 < qy1) & (x1 > qx0) & (y1 > qy0);
            assert_eq!(
                Window::new(qx0, qy0, qx1, qy1).overlaps(&o),
                want,
                "{o:?} window {qx0} {qy0} {qx1} {qy1}"
            );
        }
    }

    fn check(geoms: &[Geom]) {
        let mut grid = Grid::default();
        grid.build(geoms);
        // Remove a third of the boxes (forcing compactions): the rest must be found exactly,
        // the removed ones never again.
        let removed = |j: usize| j % 3 == 1;
        for j in (0..geoms.len()).filter(|&j| removed(j)) {
            grid.remove(j);
        }
        for (i, g) in geoms.iter().enumerate() {
            let mut seen = alloc::vec![false; geoms.len()];
            grid.for_each_overlapping(geoms, g, 0.0, |p, h| {
                assert!(!seen[p], "box {p} visited twice");
                assert_eq!(*h, geoms[p]);
                seen[p] = true;
                false
            });
            for (j, h) in geoms.iter().enumerate() {
                let want = !removed(j) && overlaps(g, h);
                assert_eq!(seen[j], want, "query {i} {g:?}, box {j} {h:?}");
            }
        }
        // Removing during a query: each box is reported once, then gone.
        let mut count = 0;
        for g in geoms {
            grid.for_each_overlapping(geoms, g, 0.0, |_, _| {
                count += 1;
                true
            });
        }
        let mut again = 0;
        for g in geoms {
            grid.for_each_overlapping(geoms, g, 0.0, |_, _| {
                again += 1;
                true
            });
        }
        assert_eq!(again, 0);
        assert!(count <= geoms.len());
    }

    /// Tall boxes side by side across the whole coordinate range.
    fn extreme_layout() -> Vec<Geom> {
        let m = BBox::<f32>::MAX_ABS_COORD;
        (0..60)
            .map(|i| {
                let x = -m + (i as f32) * (m / 30.0);
                Geom::new(&BBox::new(x, -m, (x + m / 20.0).min(m), m))
            })
            .collect()
    }

    /// Random layouts across scales: (boxes, extent, largest side).
    const LAYOUTS: [(usize, f32, f32); 6] = [
        (40, 100.0, 30.0),
        (300, 1000.0, 40.0),
        (300, 1000.0, 900.0),
        (500, 1.0, 0.05),
        (200, 1e12, 1e11),
        (200, 1e-6, 1e-7),
    ];

    #[test]
    fn finds_every_overlap_across_scales() {
        let mut s = crate::test_util::XorShift(0x9e37_79b9_7f4a_7c15);
        for &(n, extent, max_size) in &LAYOUTS {
            let geoms: Vec<Geom> = (0..n)
                .map(|_| {
                    let x = s.next_f32() * extent;
                    let y = s.next_f32() * extent * 0.5;
                    let w = s.next_f32() * s.next_f32() * max_size;
                    let h = s.next_f32() * max_size;
                    Geom::new(&BBox::new(x, y, x + w, y + h))
                })
                .collect();
            check(&geoms);
        }
    }

    /// With an IoU threshold the query may leave boxes out, but never one whose IoU (as the
    /// criteria compute it) exceeds the threshold, and never visits a non-overlapping one.
    fn check_pruned(geoms: &[Geom]) {
        let mut grid = Grid::default();
        for &t in &[
            0.0f32, 0.005, 0.01, 0.1, 0.3, 0.45, 0.5, 0.7, 0.9, 0.99, 1.0,
        ] {
            grid.build(geoms);
            for (i, g) in geoms.iter().enumerate() {
                let mut seen = alloc::vec![false; geoms.len()];
                grid.for_each_overlapping(geoms, g, t, |p, _| {
                    seen[p] = true;
                    false
                });
                for (j, h) in geoms.iter().enumerate() {
                    if g.iou(h) > t {
                        assert!(seen[j], "t {t}: query {i} {g:?} missed box {j} {h:?}");
                    }
                    if seen[j] {
                        assert!(overlaps(g, h), "t {t}: query {i} visited disjoint box {j}");
                    }
                }
            }
        }
    }

    #[test]
    fn pruned_queries_keep_every_box_above_the_threshold() {
        let mut s = crate::test_util::XorShift(0x2545_f491_4f6c_dd1d);
        for &(n, extent, max_size) in &LAYOUTS {
            // Clusters of near-copies (IoU near every threshold) and independent boxes.
            let mut geoms: Vec<Geom> = Vec::new();
            while geoms.len() < n {
                let (x, y) = (s.next_f32() * extent, s.next_f32() * extent * 0.5);
                let (w, h) = (
                    s.next_f32() * max_size,
                    s.next_f32() * s.next_f32() * max_size,
                );
                for _ in 0..1 + (s.next_f32() * 8.0) as usize {
                    let j = |s: &mut crate::test_util::XorShift| 1.0 + 0.3 * (s.next_f32() - 0.5);
                    let (jx, jy) = (
                        x + w * 0.2 * (s.next_f32() - 0.5),
                        y + h * 0.2 * (s.next_f32() - 0.5),
                    );
                    let (jw, jh) = (w * j(&mut s), h * j(&mut s));
                    geoms.push(Geom::new(&BBox::new(jx, jy, jx + jw, jy + jh)));
                }
            }
            // Exact copies and boxes one ulp apart sit on the thresholds 1.0 and just below.
            let g0 = geoms[0];
            geoms.push(g0);
            geoms.push(Geom::new(&BBox::new(g0.x0, g0.y0, g0.x1.next_up(), g0.y1)));
            check_pruned(&geoms);
        }
        check_pruned(&extreme_layout());
        // Tiny boxes far from the origin: the widths are a few ulps of the coordinates.
        let far: Vec<Geom> = (0..80)
            .map(|i| {
                let x = 1e6f32 + (i / 4) as f32 * 0.0625;
                Geom::new(&BBox::new(
                    x,
                    5e5,
                    x + 0.0625 * (1 + i % 4) as f32,
                    5e5 + 0.125,
                ))
            })
            .collect();
        check_pruned(&far);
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
        check(&extreme_layout());
    }
}
