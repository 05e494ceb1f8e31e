//! Label placement for frames with many objects: [`LabelPlacer`] makes
//! exactly the choices of [`place_label`] over the same `taken` rectangles
//! (the boxes to keep clear, then every label placed so far), without
//! scanning all of them for each of the six places a label can go.
//!
//! [`place_label`] sums the overlap of a place with every rectangle in
//! `taken`, in `taken`'s order, and compares these sums with `== 0.0` and
//! `<=`. Rectangles that do not overlap a place add exactly 0, so the same
//! float sum comes from the overlapping ones alone, in the same order:
//! [`LabelPlacer`] finds them in a uniform grid of cells (every rectangle
//! listed in each cell its bounds touch) and sums them sorted by their
//! position in `taken`. That is all it does for frames with fewer than
//! [`DENSE_MIN`] boxes, so their labels land where they always did by
//! construction.
//!
//! In a crowded frame (thousands of boxes on a 1242x375 image) each place
//! overlaps thousands of rectangles, and the exact sums alone would be
//! quadratic again. There the placer first bounds each sum with prefix-sum
//! rasters over the image's pixels (pixel `i` is the unit cell `[i, i + 1)`;
//! a rectangle with inclusive bounds `[x1, x2]` covers `[x1, x2 + 1)`, so
//! [`overlap_area`] is the area two such regions share):
//!
//! - boxes with integral corners: the exact pixel counts (integers);
//! - the other boxes: their coverage of each pixel in fixed point with
//!   `q` fraction bits, and how many pixels each touches (to bound the
//!   rounding);
//! - labels (integral: whole pixels): exact counts, rebuilt every
//!   `w * h / 256` labels (1,819 on a KITTI image), the newer ones found
//!   in a small grid of their own.
//!
//! A place whose overlaps are all integral has an exactly known sum (every
//! partial sum is an integer below 2^53). Otherwise the sum is known to
//! within a bound on the quantisation and on the rounding of the float
//! sum itself; two places are compared through these intervals, and only
//! when the intervals meet is the exact float sum taken from the grids.
//! The result is the same rectangle either way.
//!
//! [`place_label`]: super::text::place_label

use super::text::{label_candidates, overlap_area};
use crate::geometry::Rect;

/// Frames with at least this many boxes to keep clear also get the
/// prefix-sum rasters; below it the grids alone are fast.
pub const DENSE_MIN: usize = 512;

/// Side of a grid cell in pixels (larger for huge images: at most
/// `MAX_CELLS` cells a side).
const CELL: f64 = 32.0;
const MAX_CELLS: usize = 1024;
/// The largest raster, in pixels, the placer allocates (the boxes' of 32
/// bytes a pixel, built from a difference array of as many, and the
/// labels' two of 8).
const MAX_RASTER: usize = 1 << 22;
/// Most fraction bits of the fixed-point coverage.
const MAX_Q: u32 = 40;

/// Whether a rectangle can go into the indexes: finite, not huge. Others
/// make every cost the plain sum over all rectangles.
fn indexable(r: &Rect) -> bool {
    [r.x1, r.y1, r.x2, r.y2]
        .iter()
        .all(|v| v.is_finite() && v.abs() < 1e12)
}

/// Whether all four bounds are integers small enough that overlaps with
/// other such rectangles, and sums of them, are exact in `f64`.
fn integral(r: &Rect) -> bool {
    // (`fract` would be a libm call per test on x86-64.)
    let int = |v: f64| v.abs() < (1u64 << 40) as f64 && (v as i64) as f64 == v;
    int(r.x1) && int(r.y1) && int(r.x2) && int(r.y2)
}

/// `v.floor()` as an index for finite `v`, clamped to `0..n` (without the
/// libm call).
fn floor_index(v: f64, n: usize) -> usize {
    if v.is_nan() || v <= 0.0 {
        return 0;
    }
    if v >= n as f64 {
        return n - 1;
    }
    // Truncation is the floor for positive values.
    v as usize
}

/// Rectangles (by id) listed in every cell of a uniform grid over the
/// image that their bounds, widened by a pixel, touch: any rectangle with
/// a nonzero [`overlap_area`] with another shares a cell with it.
/// Rectangles outside the image land in the border cells.
/// Each entry holds `T` (an id, or the rectangle itself where the
/// lookups are hot).
#[derive(Debug, Clone)]
struct Grid<T> {
    cell: (f64, f64),
    cols: usize,
    rows: usize,
    cells: Vec<Vec<Entry<T>>>,
}

/// A rectangle in a cell, with the first column and row it touches: a
/// query meets it first in the cell at the larger first column and row of
/// the two, and counts it only there.
#[derive(Debug, Clone, Copy)]
struct Entry<T> {
    item: T,
    col: u16,
    row: u16,
}

impl<T: Copy> Grid<T> {
    fn new(bounds: (f64, f64)) -> Grid<T> {
        let side = |len: f64| {
            let len = if len.is_finite() && len >= 1.0 {
                len
            } else {
                1.0
            };
            let cell = CELL.max(len / MAX_CELLS as f64);
            (cell, ((len / cell).ceil() as usize).clamp(1, MAX_CELLS))
        };
        let ((cw, cols), (ch, rows)) = (side(bounds.0), side(bounds.1));
        Grid {
            cell: (cw, ch),
            cols,
            rows,
            cells: vec![Vec::new(); cols * rows],
        }
    }

    /// The cells `r` touches: columns and rows, inclusive. `r` is
    /// [`indexable`].
    fn span(&self, r: &Rect) -> (usize, usize, usize, usize) {
        let at = |v: f64, cell: f64, n: usize| floor_index(v / cell, n);
        (
            at(r.x1 - 1.0, self.cell.0, self.cols),
            at(r.x2 + 2.0, self.cell.0, self.cols),
            at(r.y1 - 1.0, self.cell.1, self.rows),
            at(r.y2 + 2.0, self.cell.1, self.rows),
        )
    }

    fn insert(&mut self, item: T, r: &Rect) {
        let (c0, c1, r0, r1) = self.span(r);
        let e = Entry {
            item,
            col: c0 as u16,
            row: r0 as u16,
        };
        for row in r0..=r1 {
            for col in c0..=c1 {
                self.cells[row * self.cols + col].push(e);
            }
        }
    }

    fn clear(&mut self) {
        self.cells.iter_mut().for_each(Vec::clear);
    }

    /// Whether `f` holds for a rectangle in a cell `r` touches (stops at
    /// the first).
    fn any(&self, r: &Rect, mut f: impl FnMut(T) -> bool) -> bool {
        let (c0, c1, r0, r1) = self.span(r);
        (r0..=r1).any(|row| {
            self.cells[row * self.cols + c0..=row * self.cols + c1]
                .iter()
                .any(|cell| cell.iter().any(|e| f(e.item)))
        })
    }

    /// Calls `f` once with each rectangle in the cells `r` touches.
    fn each(&self, r: &Rect, mut f: impl FnMut(T)) {
        let (c0, c1, r0, r1) = self.span(r);
        for row in r0..=r1 {
            for col in c0..=c1 {
                for e in &self.cells[row * self.cols + col] {
                    if (e.col as usize).max(c0) == col && (e.row as usize).max(r0) == row {
                        f(e.item);
                    }
                }
            }
        }
    }
}

/// The integer types the rasters count in.
trait Count:
    Copy
    + Default
    + PartialEq
    + std::ops::Add<Output = Self>
    + std::ops::Sub<Output = Self>
    + std::ops::AddAssign
    + std::ops::SubAssign
{
}
impl Count for i64 {}
impl Count for i128 {}

/// What the box raster holds per pixel (one array, so a window costs four
/// memory reads, not twelve).
#[derive(Debug, Clone, Copy, Default, PartialEq)]
struct BoxCell {
    /// The non-integral boxes' coverage in units of `2^-2q` pixels.
    frac: i128,
    /// Exact overlap counts with the integral boxes.
    ints: i64,
    /// How many non-integral boxes touch the pixel (a widened bound): 0
    /// over a window means none of them overlaps it.
    touch: i64,
}

impl std::ops::Add for BoxCell {
    type Output = BoxCell;
    fn add(self, o: BoxCell) -> BoxCell {
        BoxCell {
            frac: self.frac + o.frac,
            ints: self.ints + o.ints,
            touch: self.touch + o.touch,
        }
    }
}
impl std::ops::Sub for BoxCell {
    type Output = BoxCell;
    fn sub(self, o: BoxCell) -> BoxCell {
        BoxCell {
            frac: self.frac - o.frac,
            ints: self.ints - o.ints,
            touch: self.touch - o.touch,
        }
    }
}
impl std::ops::AddAssign for BoxCell {
    fn add_assign(&mut self, o: BoxCell) {
        *self = *self + o;
    }
}
impl std::ops::SubAssign for BoxCell {
    fn sub_assign(&mut self, o: BoxCell) {
        *self = *self - o;
    }
}
impl Count for BoxCell {}

/// Sums of a density over the pixels `[0, w) x [0, h)`, built from a
/// difference array: `add` puts a constant on a block of pixels, `sums`
/// turns the differences into inclusive 2D prefix sums of the density.
#[derive(Debug, Clone)]
struct Raster<T> {
    w: usize,
    /// `(w + 1) x (h + 1)`, row-major: the extra row and column take the
    /// closing differences and stay 0 in the density.
    data: Vec<T>,
}

impl<T: Count> Raster<T> {
    fn new(w: usize, h: usize) -> Raster<T> {
        Raster {
            w,
            data: vec![T::default(); (w + 1) * (h + 1)],
        }
    }

    /// Adds `v` to the density of the pixels `[i0, i1) x [j0, j1)`
    /// (`i1 <= w`, `j1 <= h`).
    fn add(&mut self, (i0, i1): (usize, usize), (j0, j1): (usize, usize), v: T) {
        let s = self.w + 1;
        self.data[j0 * s + i0] += v;
        self.data[j0 * s + i1] -= v;
        self.data[j1 * s + i0] -= v;
        self.data[j1 * s + i1] += v;
    }

    fn prefix(data: &mut [T], w: usize) {
        let s = w + 1;
        for row in data.chunks_mut(s) {
            for i in 1..s {
                let prev = row[i - 1];
                row[i] += prev;
            }
        }
        for j in 1..data.len() / s {
            let (done, rest) = data.split_at_mut(j * s);
            let above = &done[(j - 1) * s..];
            for (v, a) in rest[..s].iter_mut().zip(above) {
                *v += *a;
            }
        }
    }

    /// The window sums of the density added so far.
    fn sums(&self) -> Sums<T> {
        let mut data = self.data.clone();
        // Differences -> density -> inclusive prefix sums of the density.
        Self::prefix(&mut data, self.w);
        Self::prefix(&mut data, self.w);
        Sums { w: self.w, data }
    }
}

/// Inclusive 2D prefix sums of a density (see [`Raster::sums`]).
#[derive(Debug, Clone)]
struct Sums<T> {
    w: usize,
    data: Vec<T>,
}

impl<T: Count> Sums<T> {
    /// The density summed over the pixels `[x0, x1) x [y0, y1)` (inside
    /// the raster, `x0 <= x1`, `y0 <= y1`).
    fn window(&self, (x0, x1): (usize, usize), (y0, y1): (usize, usize)) -> T {
        if x0 == x1 || y0 == y1 {
            return T::default();
        }
        let s = self.w + 1;
        let at = |x: usize, y: usize| {
            if x == 0 || y == 0 {
                T::default()
            } else {
                self.data[(y - 1) * s + (x - 1)]
            }
        };
        at(x1, y1) - at(x0, y1) - at(x1, y0) + at(x0, y0)
    }
}

/// How much of each pixel of `[0, n)` the interval `[a, b)` covers, as up
/// to three runs `(first, end, coverage)`: the partial pixel at each end
/// and the whole pixels between.
fn runs(a: f64, b: f64, n: usize) -> ([(usize, usize, f64); 3], usize) {
    let mut out = [(0, 0, 0.0); 3];
    let (a, b) = (a.max(0.0), b.min(n as f64));
    if a.is_nan() || b.is_nan() || a >= b {
        return (out, 0);
    }
    let (ia, ib) = (a.floor(), b.floor());
    if ia == ib {
        out[0] = (ia as usize, ia as usize + 1, b - a);
        return (out, 1);
    }
    let mut k = 0;
    out[k] = (ia as usize, ia as usize + 1, ia + 1.0 - a);
    k += 1;
    if ib > ia + 1.0 {
        out[k] = (ia as usize + 1, ib as usize, 1.0);
        k += 1;
    }
    if b > ib {
        out[k] = (ib as usize, ib as usize + 1, b - ib);
        k += 1;
    }
    (out, k)
}

/// The pixel window `[x0, x1) x [y0, y1)` a rectangle covers, when it is
/// integral and inside `[0, w) x [0, h)`.
fn window_of(r: &Rect, w: usize, h: usize) -> Option<((usize, usize), (usize, usize))> {
    let (x0, x1, y0, y1) = (r.x1, r.x2 + 1.0, r.y1, r.y2 + 1.0);
    let inside = integral(r)
        && x0 >= 0.0
        && y0 >= 0.0
        && x0 <= x1
        && y0 <= y1
        && x1 <= w as f64
        && y1 <= h as f64;
    inside.then_some(((x0 as usize, x1 as usize), (y0 as usize, y1 as usize)))
}

/// An integral rectangle clamped to `[0, w) x [0, h)`: its pixel window,
/// `None` when it covers none.
fn clamped_window(r: &Rect, w: usize, h: usize) -> Option<((usize, usize), (usize, usize))> {
    let x0 = r.x1.max(0.0);
    let x1 = (r.x2 + 1.0).min(w as f64);
    let y0 = r.y1.max(0.0);
    let y1 = (r.y2 + 1.0).min(h as f64);
    (x0 < x1 && y0 < y1).then_some(((x0 as usize, x1 as usize), (y0 as usize, y1 as usize)))
}

/// The rasters of a crowded frame.
#[derive(Debug, Clone)]
struct Dense {
    w: usize,
    h: usize,
    /// Fraction bits of [`BoxCell::frac`].
    q: u32,
    boxes: Sums<BoxCell>,
    /// The labels in `label_sums`, as differences (kept to add more).
    label_raster: Raster<i64>,
    label_sums: Sums<i64>,
    /// The labels since the last rebuild of `label_sums`, and any label
    /// that cannot go into it (not integral): listed in `recent`.
    recent: Grid<(Rect, bool)>,
    recent_ids: Vec<u32>,
    /// Rebuild `label_sums` when `recent_ids` has this many integral labels.
    rebuild_at: usize,
    pending: usize,
}

/// What a place costs: exactly, or to within `tol` of `est`.
#[derive(Debug, Clone, Copy)]
enum Cost {
    Exact(f64),
    Near { est: f64, tol: f64 },
}

impl Cost {
    fn range(&self) -> (f64, f64) {
        match *self {
            Cost::Exact(c) => (c, c),
            Cost::Near { est, tol } => (est - tol, est + tol),
        }
    }
}

/// Places labels as [`place_label`](super::text::place_label) does with
/// `taken` = the boxes given to [`LabelPlacer::new`] followed by every
/// label passed to [`LabelPlacer::add_label`], in that order.
#[derive(Debug, Clone)]
pub struct LabelPlacer {
    bounds: (f64, f64),
    /// `taken`: the boxes, then the labels.
    rects: Vec<Rect>,
    n_boxes: usize,
    boxes: Grid<u32>,
    labels: Grid<u32>,
    /// Some rectangle is not [`indexable`]: every cost is the plain sum.
    plain: bool,
    dense: Option<Dense>,
    scratch: Vec<u32>,
}

impl LabelPlacer {
    /// A placer over an image of `bounds` that keeps `boxes` clear.
    pub fn new(bounds: (f64, f64), boxes: Vec<Rect>) -> LabelPlacer {
        LabelPlacer::with_dense_min(bounds, boxes, DENSE_MIN)
    }

    /// As [`LabelPlacer::new`], with the rasters from `dense_min` boxes on
    /// (for tests: the choices are the same either way).
    pub fn with_dense_min(bounds: (f64, f64), boxes: Vec<Rect>, dense_min: usize) -> LabelPlacer {
        let mut grid = Grid::new(bounds);
        let plain = !boxes.iter().all(indexable) || boxes.len() >= u32::MAX as usize / 2;
        if !plain {
            for (id, r) in boxes.iter().enumerate() {
                grid.insert(id as u32, r);
            }
        }
        let dense = if plain || boxes.len() < dense_min {
            None
        } else {
            Dense::new(bounds, &boxes)
        };
        LabelPlacer {
            bounds,
            n_boxes: boxes.len(),
            rects: boxes,
            boxes: grid,
            labels: Grid::new(bounds),
            plain,
            dense,
            scratch: Vec::new(),
        }
    }

    /// Whether the prefix-sum rasters are in use.
    pub fn is_dense(&self) -> bool {
        self.dense.is_some()
    }

    /// Where a label of `size` goes for `anchor`: exactly
    /// [`place_label`](super::text::place_label)`(size, anchor, bounds,
    /// taken, below_first, gap)`.
    pub fn place(&mut self, size: (f64, f64), anchor: &Rect, below_first: bool, gap: f64) -> Rect {
        let candidates = label_candidates(size, anchor, self.bounds, below_first, gap);
        // (cost, rect, fits) of the cheapest place so far.
        let mut best: Option<(Cost, Rect, bool)> = None;
        for (k, &(fits, r)) in candidates.iter().enumerate() {
            // The same place again costs the same: never zero (it would
            // have been taken) and never below the best.
            if candidates[..k].iter().any(|&(f, p)| f == fits && p == r) {
                continue;
            }
            // A place that does not fit costs at least 10^9 (the sum is not
            // negative): it cannot beat a best certainly below that.
            if !fits && best.is_some_and(|b| b.0.range().1 < 1e9) {
                continue;
            }
            let cost = self.cost(&r, fits);
            if matches!(cost, Cost::Exact(c) if c == 0.0) {
                return r;
            }
            let Some(b) = best else {
                best = Some((cost, r, fits));
                continue;
            };
            let (lo, hi) = cost.range();
            let (b_lo, b_hi) = b.0.range();
            if hi < b_lo {
                // Certainly cheaper.
                best = Some((cost, r, fits));
            } else if lo < b_hi {
                // The intervals meet: compare the exact sums as
                // `place_label` does (`best <= cost` keeps the best).
                let c = self.exact_cost(&r, fits);
                let bc = match b.0 {
                    Cost::Exact(v) => v,
                    Cost::Near { .. } => self.exact_cost(&b.1, b.2),
                };
                best = Some(if bc <= c {
                    (Cost::Exact(bc), b.1, b.2)
                } else {
                    (Cost::Exact(c), r, fits)
                });
            }
        }
        best.expect("six candidates").1
    }

    /// Adds a label to `taken`.
    pub fn add_label(&mut self, r: Rect) {
        let id = self.rects.len() as u32;
        self.rects.push(r);
        if self.plain || !indexable(&r) || id >= u32::MAX / 2 {
            self.plain = true;
            self.dense = None;
            return;
        }
        self.labels.insert(id, &r);
        if let Some(d) = &mut self.dense {
            d.add_label(id, &r, &self.rects);
        }
    }

    /// Whether `r` overlaps a label added so far (`overlap_area > 0`).
    pub fn overlaps_label(&self, r: &Rect) -> bool {
        let labels = &self.rects[self.n_boxes..];
        if self.plain || !indexable(r) {
            return labels.iter().any(|p| overlap_area(r, p) > 0.0);
        }
        let hit = |id: u32| overlap_area(r, &self.rects[id as usize]) > 0.0;
        if let Some(d) = &self.dense {
            if let Some(win) = window_of(r, d.w, d.h) {
                return d.label_sums.window(win.0, win.1) > 0
                    || d.recent.any(r, |(p, _)| overlap_area(r, &p) > 0.0);
            }
        }
        self.labels.any(r, hit)
    }

    /// The cost [`place_label`](super::text::place_label) computes for
    /// `r`, bit for bit: the overlaps with `taken` summed in its order.
    fn exact_cost(&mut self, r: &Rect, fits: bool) -> f64 {
        let penalty = if fits { 0.0 } else { 1e9 };
        if self.plain || !indexable(r) {
            return super::text::placement_cost(r, fits, &self.rects);
        }
        // Ids are positions in `taken` (box ids below label ids): sorted,
        // they are its order.
        let ids = &mut self.scratch;
        ids.clear();
        self.boxes.each(r, |id| ids.push(id));
        self.labels.each(r, |id| ids.push(id));
        ids.sort_unstable();
        ids.iter()
            .map(|&id| overlap_area(r, &self.rects[id as usize]))
            .sum::<f64>()
            + penalty
    }

    /// The cost of `r`: exact, or an interval from the rasters.
    fn cost(&mut self, r: &Rect, fits: bool) -> Cost {
        let Some(d) = &self.dense else {
            return Cost::Exact(self.exact_cost(r, fits));
        };
        let Some((wx, wy)) = window_of(r, d.w, d.h) else {
            return Cost::Exact(self.exact_cost(r, fits));
        };
        let penalty = if fits { 0.0 } else { 1e9 };
        let cell = d.boxes.window(wx, wy);
        let ints = cell.ints + d.label_sums.window(wx, wy);
        // The newer labels.
        let (mut recent_int, mut loose, mut n_loose) = (0i64, 0.0f64, 0usize);
        d.recent.each(r, |(p, int)| {
            let a = overlap_area(r, &p);
            if int {
                recent_int += a as i64;
            } else if a != 0.0 {
                loose += a;
                n_loose += 1;
            }
        });
        let ints = ints + recent_int;
        let touch = cell.touch;
        if touch == 0 && n_loose == 0 {
            // Every nonzero term is an integer and so is every partial sum.
            return Cost::Exact(ints as f64 + penalty);
        }
        if fits && ints == 0 && n_loose == 0 {
            // Zero exactly when no non-integral box overlaps.
            let rects = &self.rects;
            if !self
                .boxes
                .any(r, |id| overlap_area(r, &rects[id as usize]) > 0.0)
            {
                return Cost::Exact(0.0);
            }
        }
        let eps = f64::EPSILON;
        let frac = cell.frac as f64 * 0.5f64.powi(2 * d.q as i32);
        let sum = ints as f64 + frac + loose;
        // Coordinates of overlapping pairs lie in [-1, span].
        let span = d.w.max(d.h) as f64 + 3.0;
        let (qw, qh) = ((wx.1 - wx.0) as f64, (wy.1 - wy.0) as f64);
        // Quantisation of each overlapping non-integral box (at most
        // `touch` of them), and the rounding of each float term.
        let per_term = (qw + qh + 1.0) * 0.5f64.powi(d.q as i32) + 4.0 * eps * span * span;
        let tol = touch as f64 * per_term
            + n_loose as f64 * 4.0 * eps * span * span
            + eps * frac.abs()
            // The sequential float sum, then the penalty.
            + (self.rects.len() as f64 + 2.0) * eps * (sum.abs() + 1.0)
            + eps * (sum.abs() + penalty);
        Cost::Near {
            est: sum + penalty,
            tol: 2.0 * tol + 1e-9,
        }
    }
}

impl Dense {
    fn new(bounds: (f64, f64), boxes: &[Rect]) -> Option<Dense> {
        let (bw, bh) = bounds;
        let ok = bw.fract() == 0.0 && bh.fract() == 0.0 && bw >= 1.0 && bh >= 1.0;
        if !ok || (bw + 1.0) * (bh + 1.0) > MAX_RASTER as f64 {
            return None;
        }
        let (w, h) = (bw as usize, bh as usize);
        let pixels = ((w + 1) * (h + 1)) as f64;
        // The total of each raster stays below 2^52 (exact as f64) and the
        // fixed-point one below 2^120.
        let mass = (boxes.len() as f64 + 1.0) * pixels;
        if mass >= 2f64.powi(52) {
            return None;
        }
        let q = (((120.0 - mass.log2()) / 2.0).floor() as u32).min(MAX_Q);
        if q < 8 {
            return None;
        }
        let one = 2f64.powi(q as i32);
        let mut raster = Raster::<BoxCell>::new(w, h);
        let cell = |frac, ints, touch| BoxCell { frac, ints, touch };
        for r in boxes {
            if integral(r) {
                if let Some((x, y)) = clamped_window(r, w, h) {
                    raster.add(x, y, cell(0, 1, 0));
                }
                continue;
            }
            // Touched pixels, from bounds widened by a millionth of a pixel
            // (the float `x2 + 1` may round down onto a pixel edge).
            let (xs, nx) = runs(r.x1 - 1e-6, r.x2 + 1.0 + 1e-6, w);
            let (ys, ny) = runs(r.y1 - 1e-6, r.y2 + 1.0 + 1e-6, h);
            if nx > 0 && ny > 0 {
                let (x, y) = ((xs[0].0, xs[nx - 1].1), (ys[0].0, ys[ny - 1].1));
                raster.add(x, y, cell(0, 0, 1));
            }
            let (xs, nx) = runs(r.x1, r.x2 + 1.0, w);
            let (ys, ny) = runs(r.y1, r.y2 + 1.0, h);
            for &(i0, i1, cx) in &xs[..nx] {
                for &(j0, j1, cy) in &ys[..ny] {
                    let v = (cx * one).round() as i128 * (cy * one).round() as i128;
                    raster.add((i0, i1), (j0, j1), cell(v, 0, 0));
                }
            }
        }
        let label_raster = Raster::<i64>::new(w, h);
        Some(Dense {
            w,
            h,
            q,
            boxes: raster.sums(),
            label_sums: label_raster.sums(),
            label_raster,
            recent: Grid::new(bounds),
            recent_ids: Vec::new(),
            rebuild_at: (w * h / 256).max(64),
            pending: 0,
        })
    }

    fn add_label(&mut self, id: u32, r: &Rect, rects: &[Rect]) {
        self.recent.insert((*r, integral(r)), r);
        self.recent_ids.push(id);
        if integral(r) {
            self.pending += 1;
        }
        if self.pending < self.rebuild_at {
            return;
        }
        // Move the integral recent labels into the counts; the others stay.
        self.recent.clear();
        let ids = std::mem::take(&mut self.recent_ids);
        for id in ids {
            let p = &rects[id as usize];
            if integral(p) {
                if let Some((x, y)) = clamped_window(p, self.w, self.h) {
                    self.label_raster.add(x, y, 1);
                }
            } else {
                self.recent.insert((*p, false), p);
                self.recent_ids.push(id);
            }
        }
        self.pending = 0;
        self.label_sums = self.label_raster.sums();
    }
}

#[cfg(test)]
mod tests {
    use super::super::text::place_label;
    use super::*;

    /// A small deterministic generator (xorshift64*).
    struct Rng(u64);
    impl Rng {
        fn next(&mut self) -> u64 {
            self.0 ^= self.0 >> 12;
            self.0 ^= self.0 << 25;
            self.0 ^= self.0 >> 27;
            self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
        }
        fn unit(&mut self) -> f64 {
            (self.next() >> 11) as f64 / (1u64 << 53) as f64
        }
        fn range(&mut self, lo: f64, hi: f64) -> f64 {
            lo + (hi - lo) * self.unit()
        }
        /// Two decimals, as label files have them.
        fn coord(&mut self, lo: f64, hi: f64) -> f64 {
            (self.range(lo, hi) * 100.0).round() / 100.0
        }
    }

    /// A scene: boxes, and labels of integral sizes anchored on them.
    fn scene(rng: &mut Rng, n: usize, bounds: (f64, f64), style: u32) -> Vec<(Rect, (f64, f64))> {
        let mut out = Vec::new();
        for k in 0..n {
            let (x, y) = match style {
                // Many copies of a few boxes.
                1 => ((k % 3) as f64 * 40.5, (k % 2) as f64 * 30.25),
                _ => (
                    rng.coord(-30.0, bounds.0 + 10.0),
                    rng.coord(-10.0, bounds.1 + 5.0),
                ),
            };
            let (w, h) = (rng.coord(2.0, 80.0), rng.coord(2.0, 50.0));
            let b = match style {
                // Integral boxes: many exact ties.
                2 => Rect::new(x.round(), y.round(), (x + w).round(), (y + h).round()),
                1 => Rect::new(x, y, x + 30.75, y + 20.5),
                _ => Rect::new(x, y, x + w, y + h),
            };
            let size = (rng.range(5.0, 70.0).ceil(), rng.range(4.0, 18.0).ceil());
            out.push((b, size));
        }
        out
    }

    /// Places every label of a scene the plain way and through the
    /// placer; both must agree on every label.
    fn agree(seed: u64, n: usize, bounds: (f64, f64), style: u32, dense_min: usize) {
        let mut rng = Rng(seed.wrapping_mul(0x9e37_79b9_7f4a_7c15) | 1);
        let objects = scene(&mut rng, n, bounds, style);
        let extra: Vec<Rect> = (0..n / 4)
            .map(|_| {
                let (x, y) = (rng.coord(0.0, bounds.0), rng.coord(0.0, bounds.1));
                Rect::new(x, y, x + rng.coord(1.0, 40.0), y + rng.coord(1.0, 30.0))
            })
            .collect();
        let mut taken: Vec<Rect> = objects.iter().map(|o| o.0).chain(extra.clone()).collect();
        let mut placer = LabelPlacer::with_dense_min(bounds, taken.clone(), dense_min);
        assert_eq!(placer.is_dense(), taken.len() >= dense_min, "seed {seed}");
        let mut labels: Vec<Rect> = Vec::new();
        for (k, (anchor, size)) in objects.iter().enumerate() {
            let below = k % 5 == 0;
            let want = place_label(*size, anchor, bounds, &taken, below, 3.0);
            let got = placer.place(*size, anchor, below, 3.0);
            assert_eq!(got, want, "seed {seed} style {style} label {k}");
            // The second set's rule: skipped where it covers a label.
            let covers = labels.iter().any(|p| overlap_area(&want, p) > 0.0);
            assert_eq!(
                placer.overlaps_label(&want),
                covers,
                "seed {seed} label {k}"
            );
            if k % 7 == 3 && covers {
                continue;
            }
            taken.push(want);
            labels.push(want);
            placer.add_label(want);
        }
        for extra in &extra {
            let covers = labels.iter().any(|p| overlap_area(extra, p) > 0.0);
            assert_eq!(placer.overlaps_label(extra), covers, "seed {seed}");
        }
    }

    #[test]
    fn the_grid_places_labels_as_the_plain_scan_does() {
        for seed in 0..40 {
            let n = [1, 5, 20, 60, 150][seed as usize % 5];
            agree(seed, n, (300.0, 120.0), seed as u32 % 3, usize::MAX);
        }
    }

    #[test]
    fn the_rasters_place_labels_as_the_plain_scan_does() {
        for seed in 0..24 {
            let n = [10, 80, 300, 700][seed as usize % 4];
            let bounds = [(300.0, 120.0), (97.0, 61.0), (640.0, 200.0)][seed as usize % 3];
            agree(seed, n, bounds, seed as u32 % 3, 0);
        }
        // Rebuilds of the label counts (every 64 labels on this small
        // image) interleaved with placements.
        agree(99, 1500, (200.0, 80.0), 0, 0);
        agree(98, 1500, (200.0, 80.0), 2, 0);
    }

    #[test]
    fn odd_rectangles_fall_back_to_the_plain_sum() {
        let bounds = (100.0, 50.0);
        let boxes = vec![
            Rect::new(10.0, 10.0, 30.0, 30.0),
            Rect::new(f64::NAN, 0.0, 5.0, 5.0),
            Rect::new(-1e300, 20.0, 1e300, 22.0),
        ];
        for dense_min in [0, usize::MAX] {
            let mut placer = LabelPlacer::with_dense_min(bounds, boxes.clone(), dense_min);
            assert!(!placer.is_dense());
            let want = place_label((20.0, 8.0), &boxes[0], bounds, &boxes, false, 3.0);
            assert_eq!(placer.place((20.0, 8.0), &boxes[0], false, 3.0), want);
        }
    }

    #[test]
    fn window_sums_match_the_pixels() {
        let mut r = Raster::<i64>::new(7, 5);
        r.add((1, 4), (0, 2), 2);
        r.add((0, 7), (4, 5), 1);
        r.add((3, 3), (1, 4), 9);
        let s = r.sums();
        let density = |x: usize, y: usize| -> i64 {
            let a = if (1..4).contains(&x) && y < 2 { 2 } else { 0 };
            a + if y == 4 { 1 } else { 0 }
        };
        for x0 in 0..=7 {
            for x1 in x0..=7 {
                for y0 in 0..=5 {
                    for y1 in y0..=5 {
                        let want: i64 = (x0..x1)
                            .flat_map(|x| (y0..y1).map(move |y| (x, y)))
                            .map(|(x, y)| density(x, y))
                            .sum();
                        assert_eq!(s.window((x0, x1), (y0, y1)), want);
                    }
                }
            }
        }
        // Runs: partial ends and whole pixels between, clamped.
        let (v, n) = runs(1.25, 4.5, 10);
        assert_eq!(&v[..n], &[(1, 2, 0.75), (2, 4, 1.0), (4, 5, 0.5)]);
        let (v, n) = runs(-3.0, 2.0, 10);
        assert_eq!(&v[..n], &[(0, 1, 1.0), (1, 2, 1.0)]);
        assert_eq!(runs(3.2, 3.7, 10).1, 1);
        assert_eq!(runs(12.0, 13.0, 10).1, 0);
    }
}
