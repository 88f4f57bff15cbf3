//! Circular, seam-closed dynamic-programming path search: the one implementation behind
//! the graph-search warp estimator of `oct-denurd` and the classical surface encoders of
//! `oct-acenet`.
//!
//! A cost table `(n_rows, n_states)` is read as `n_rows` steps around a circle (A-lines of
//! a B-scan, rows of a correlation matrix), each in one of `n_states` states (a depth, a
//! correlation column). A path picks one state per row; moving between rows costs
//! [`CircularPathSearch::step_cost`] per state of change and may change by at most
//! [`CircularPathSearch::max_step`]. The search returns the path of least total cost.
//!
//! The circle has no first row, so the rows are unrolled: the sequence runs over
//! `seam_margin` rows before row 0, all `n_rows` rows, and `seam_margin` rows after the
//! last, and the path is read off the middle `n_rows`. Both ends of the circle then sit
//! inside a longer continuous path, which closes the path across the 0/360 seam without
//! fixing a start state. The search is exact for the unrolled sequence
//! ([`CircularPath::total_cost`]); it is not an exact minimum over closed cycles.
//!
//! With [`CircularPathSearch::absent_cost`] set, the last column of the table is an
//! *absent* state (no surface on this row): entering or leaving it costs the switch cost,
//! staying in it costs nothing beyond its own column. With
//! [`CircularPathSearch::jump_cost`] set, a present state may also move to any other
//! present state for that cost (a jump), at `O(1)` extra work per cell.
//!
//! Ties, so the answer is the same on every machine: a row's predecessor is the cheapest,
//! then the nearest (the same state first), then the lower state, and the absent state
//! before any present one; the path ends in the cheapest state, then the one nearest the
//! middle of the present states, then the lower. Back-pointers are `u32`, so any
//! `max_step` below the number of states works.
//!
//! ```
//! use ndarray::Array2;
//! use oct_core::path::CircularPathSearch;
//! // A cheap valley along state 3, with one row where state 5 is cheaper.
//! let mut cost = Array2::<f32>::ones((16, 8));
//! for r in 0..16 { cost[[r, 3]] = 0.0; }
//! cost[[7, 5]] = -5.0;
//! let search = CircularPathSearch { max_step: 1, step_cost: 0.1, seam_margin: 8, absent_cost: None, jump_cost: None };
//! let path = search.solve(cost.view())?;
//! assert_eq!(path.states.len(), 16);
//! assert_eq!(path.states[0], 3);
//! assert_eq!(path.states[7], 5); // -5 outweighs the detour (two steps each way)
//! assert!(path.states.windows(2).all(|w| w[0].abs_diff(w[1]) <= 1));
//! # Ok::<(), oct_core::Error>(())
//! ```

use ndarray::ArrayView2;

use crate::{Error, Result};

/// The settings of a circular path search ([module docs](self)).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct CircularPathSearch {
    /// Largest change of state between consecutive rows (present states only).
    pub max_step: usize,
    /// Cost per state of change between consecutive rows (finite, `>= 0`; 0 for a pure
    /// bounded-step search).
    pub step_cost: f64,
    /// Rows of unrolling on each side of the circle (clamped to the number of rows).
    pub seam_margin: usize,
    /// `Some(switch)`: the last column is the absent state, and entering or leaving it
    /// costs `switch` (finite, `>= 0`). `None`: every column is a present state.
    pub absent_cost: Option<f64>,
    /// `Some(jump)`: a move between present states of any size costs at most `jump`
    /// (finite, `>= 0`): a move within `max_step` costs `min(step_cost t, jump)`, a wider
    /// one `jump`. A tissue surface that leaves the sheath on a steep flank moves tens of
    /// px between neighbouring A-lines. `None`: moves beyond `max_step` are impossible.
    pub jump_cost: Option<f64>,
}

/// The path a [`CircularPathSearch`] found.
#[derive(Debug, Clone, PartialEq)]
pub struct CircularPath {
    /// One state per row, in row order: a column index, or the absent column (the last)
    /// when [`CircularPathSearch::absent_cost`] is set.
    pub states: Vec<usize>,
    /// The whole unrolled path, `seam_margin` rows before row 0 to `seam_margin` rows after
    /// the last; `states[r] == unrolled[seam_margin + r]`.
    pub unrolled: Vec<usize>,
    /// The seam margin used (the setting clamped to the number of rows).
    pub seam_margin: usize,
    /// Total cost of the unrolled path: its cells plus its steps and switches. The search
    /// is exact for it: no other path over the unrolled rows costs less.
    pub total_cost: f64,
}

impl CircularPath {
    /// The states with the absent column mapped to `None` (for a search with an absent
    /// state over `n_states` columns).
    pub fn present(&self, n_states: usize) -> Vec<Option<usize>> {
        self.states.iter().map(|&s| if s + 1 == n_states { None } else { Some(s) }).collect()
    }
}

/// Sub-pixel offset of a discrete maximum: the vertex of the parabola through the samples
/// `left`, `centre`, `right` at -1, 0 and +1, in `[-0.5, 0.5]`; 0 when they do not bend
/// down (a flat or rising triple has no maximum between them). The refinement behind the
/// sub-pixel paths and correlation peaks of `oct-denurd` and `oct-acenet`.
///
/// ```
/// use oct_core::path::parabolic_offset;
/// // Samples of -(x - 0.25)^2 at -1, 0, 1: the vertex is at 0.25.
/// let f = |x: f32| -(x - 0.25) * (x - 0.25);
/// assert!((parabolic_offset(f(-1.0), f(0.0), f(1.0)) - 0.25).abs() < 1e-6);
/// assert_eq!(parabolic_offset(1.0, 1.0, 1.0), 0.0);
/// ```
#[inline]
pub fn parabolic_offset(left: f32, centre: f32, right: f32) -> f32 {
    let den = left - 2.0 * centre + right;
    if den < 0.0 { (0.5 * (left - right) / den).clamp(-0.5, 0.5) } else { 0.0 }
}

impl CircularPathSearch {
    /// Finds the least-cost path through `cost` (`(n_rows, n_states)`). Cells may be
    /// `+inf` (a forbidden state); NaN and `-inf` are refused, as are an empty table and
    /// out-of-range settings.
    pub fn solve(&self, cost: ArrayView2<'_, f32>) -> Result<CircularPath> {
        self.run::<f64>(cost, 1.0)
    }

    /// As [`CircularPathSearch::solve`], accumulating in `f32` instead of `f64`, as the
    /// classical surface encoders do on their depth tables. The tie rules are the same, but
    /// sums are rounded to `f32`, so two paths whose costs differ by less than that
    /// rounding may swap; [`CircularPath::total_cost`] is the `f32` total.
    pub fn solve_f32(&self, cost: ArrayView2<'_, f32>) -> Result<CircularPath> {
        self.run::<f32>(cost, 1.0)
    }

    /// As [`CircularPathSearch::solve`] for a table of scores: the path of greatest total
    /// score, step and switch costs subtracted ([`CircularPath::total_cost`] is then minus
    /// that total). Cells may be `-inf` (forbidden); NaN and `+inf` are refused.
    pub fn solve_max(&self, score: ArrayView2<'_, f32>) -> Result<CircularPath> {
        self.run::<f64>(score, -1.0)
    }

    /// The search over `sign * table`, accumulating in `A`.
    fn run<A: Accumulator>(&self, cost: ArrayView2<'_, f32>, sign: f64) -> Result<CircularPath> {
        let (n, states) = cost.dim();
        let present = if self.absent_cost.is_some() { states.saturating_sub(1) } else { states };
        if n == 0 || present == 0 {
            return Err(Error::param(
                "cost",
                format!("{n}x{states}"),
                if self.absent_cost.is_some() {
                    "needs at least 1 row and 2 columns (a present state and the absent one)"
                } else {
                    "needs at least 1 row and 1 column"
                },
            ));
        }
        if states >= u32::MAX as usize {
            return Err(Error::param("cost", format!("{n}x{states}"), "too many states for the back-pointers"));
        }
        if !(self.step_cost.is_finite() && self.step_cost >= 0.0) {
            return Err(Error::param("step_cost", self.step_cost, "must be finite and >= 0"));
        }
        if let Some(sw) = self.absent_cost
            && !(sw.is_finite() && sw >= 0.0)
        {
            return Err(Error::param("absent_cost", sw, "must be finite and >= 0"));
        }
        if let Some(j) = self.jump_cost
            && !(j.is_finite() && j >= 0.0)
        {
            return Err(Error::param("jump_cost", j, "must be finite and >= 0"));
        }
        let e = self.seam_margin.min(n);
        let m = n + 2 * e;
        let row = |k: usize| (k + n - e % n) % n;
        let step = self.max_step.min(present - 1);
        let lambda = self.step_cost;
        let absent = self.absent_cost.map(|sw| (present, A::from_f64(sw)));
        let jump = self.jump_cost.map(A::from_f64);
        let sign = A::from_f64(sign);
        let inf = A::from_f64(f64::INFINITY);
        let table = cost.as_standard_layout();
        let cells = table.as_slice().expect("standard layout");
        // One flat scan (the table is contiguous now): NaN, and the infinity of the wrong
        // sign, are refused.
        let forbidden = if sign > A::from_f64(0.0) { f32::NEG_INFINITY } else { f32::INFINITY };
        if let Some(i) = cells.iter().position(|&v| v.is_nan() || v == forbidden) {
            let (r, c) = (i / states, i % states);
            return Err(Error::NonFinite { what: "path-search cost", index: vec![r, c], value: f64::from(cells[i]) });
        }
        let cell_row = |k: usize| &cells[row(k) * states..(row(k) + 1) * states];
        let mut acc: Vec<A> = cell_row(0).iter().map(|&c| sign * A::from_f32(c)).collect();
        let mut next = vec![A::from_f64(0.0); states];
        let mut back = vec![0u32; m * states];
        // The penalty of t states of change, t = 0 ..= step.
        let penalty: Vec<A> = (0..=step)
            .map(|t| A::from_f64(self.jump_cost.map_or(lambda * t as f64, |j| (lambda * t as f64).min(j))))
            .collect();
        for k in 1..m {
            let here = cell_row(k);
            // The cheapest present state of the last row: the origin of every jump.
            let (best_p, arg_p) = if jump.is_some() || absent.is_some() {
                acc[..present].iter().enumerate().fold((inf, 0), |b, (d, &v)| if v < b.0 { (v, d) } else { b })
            } else {
                (inf, 0)
            };
            let from = &mut back[k * states..(k + 1) * states];
            for d in 0..present {
                // A state that costs +inf here is on no finite path: its predecessor does
                // not matter, so it is not searched (cost tables mark excluded depths so).
                let c = sign * A::from_f32(here[d]);
                if c == inf {
                    (next[d], from[d]) = (c, d as u32);
                    continue;
                }
                // The tie rule: the cheapest, then the nearest, then the lower state. The
                // candidates are visited in that order (distance t = 1, 2, ...; at each
                // distance the lower state first) and a strict `<` keeps the first of equals.
                let (mut best, mut arg) = (acc[d], d);
                if step == 1 {
                    // The common case (graph search), in the same order: below, then above.
                    if d > 0 && acc[d - 1] + penalty[1] < best {
                        (best, arg) = (acc[d - 1] + penalty[1], d - 1);
                    }
                    if d + 1 < present && acc[d + 1] + penalty[1] < best {
                        (best, arg) = (acc[d + 1] + penalty[1], d + 1);
                    }
                } else {
                    step_search(&acc, &penalty, d, step, present, &mut best, &mut arg);
                }
                if let Some(j) = jump
                    && best_p + j < best
                {
                    (best, arg) = (best_p + j, arg_p);
                }
                if let Some((ab, sw)) = absent {
                    let v = acc[ab] + sw;
                    if v <= best {
                        (best, arg) = (v, ab);
                    }
                }
                next[d] = c + best;
                from[d] = arg as u32;
            }
            if let Some((ab, sw)) = absent {
                let (stay, enter) = (acc[ab], best_p + sw);
                let (best, arg) = if stay <= enter { (stay, ab) } else { (enter, arg_p) };
                next[ab] = sign * A::from_f32(here[ab]) + best;
                from[ab] = arg as u32;
            }
            std::mem::swap(&mut acc, &mut next);
        }
        let mid = (present - 1) / 2;
        let mut end = 0usize;
        for s in 1..states {
            let (a, b) = (acc[s], acc[end]);
            if a < b || (a == b && s.abs_diff(mid) < end.abs_diff(mid)) {
                end = s;
            }
        }
        let total_cost = acc[end].to_f64();
        let mut unrolled = vec![0usize; m];
        let mut s = end;
        for k in (0..m).rev() {
            unrolled[k] = s;
            if k > 0 {
                s = back[k * states + s] as usize;
            }
        }
        let states = unrolled[e..e + n].to_vec();
        Ok(CircularPath { states, unrolled, seam_margin: e, total_cost })
    }
}

/// The predecessor of state `d` among those up to `step` away (`step >= 2`), improving
/// `best` / `arg` in the tie order: distance 1, 2, ..., the lower state first at each
/// distance; a strict `<` keeps the first of equals. Slices, zipped, so the loop has no
/// bounds checks: `lows[below - t] = acc[d - t]`, `highs[t - 1] = acc[d + t]`,
/// `pens[t - 1] = penalty[t]`.
#[inline]
fn step_search<A: Accumulator>(
    acc: &[A],
    penalty: &[A],
    d: usize,
    step: usize,
    present: usize,
    best: &mut A,
    arg: &mut usize,
) {
    let (below, above) = (d - d.saturating_sub(step), (d + step).min(present - 1) - d);
    let both = below.min(above);
    let (lows, highs, pens) = (&acc[d - below..d], &acc[d + 1..d + 1 + above], &penalty[1..]);
    let (mut b, mut a) = (*best, *arg);
    let pairs = lows[below - both..].iter().rev().zip(&highs[..both]).zip(&pens[..both]);
    for (i, ((&lo, &hi), &pen)) in pairs.enumerate() {
        let (lo, hi) = (lo + pen, hi + pen);
        if lo < b {
            (b, a) = (lo, d - (i + 1));
        }
        if hi < b {
            (b, a) = (hi, d + (i + 1));
        }
    }
    for (i, (&v, &pen)) in lows[..below - both].iter().rev().zip(&pens[both..below]).enumerate() {
        let v = v + pen;
        if v < b {
            (b, a) = (v, d - (both + 1 + i));
        }
    }
    for (i, (&v, &pen)) in highs[both..].iter().zip(&pens[both..above]).enumerate() {
        let v = v + pen;
        if v < b {
            (b, a) = (v, d + (both + 1 + i));
        }
    }
    (*best, *arg) = (b, a);
}

/// The number type the search accumulates in (`f32` or `f64`).
trait Accumulator: Copy + PartialOrd + std::ops::Add<Output = Self> + std::ops::Mul<Output = Self> {
    fn from_f32(v: f32) -> Self;
    fn from_f64(v: f64) -> Self;
    fn to_f64(self) -> f64;
}

impl Accumulator for f32 {
    fn from_f32(v: f32) -> Self {
        v
    }
    fn from_f64(v: f64) -> Self {
        v as f32
    }
    fn to_f64(self) -> f64 {
        f64::from(self)
    }
}

impl Accumulator for f64 {
    fn from_f32(v: f32) -> Self {
        f64::from(v)
    }
    fn from_f64(v: f64) -> Self {
        v
    }
    fn to_f64(self) -> f64 {
        self
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use ndarray::Array2;
    use proptest::prelude::*;

    /// Cost of an unrolled path by the rules of the module docs (brute-force reference).
    fn path_cost(cost: &Array2<f32>, s: &CircularPathSearch, path: &[usize], e: usize) -> Option<f64> {
        let (n, states) = cost.dim();
        let absent = s.absent_cost.map(|_| states - 1);
        let mut total = 0.0f64;
        for (k, &st) in path.iter().enumerate() {
            total += cost[[(k + n - e % n) % n, st]] as f64;
            if k > 0 {
                let prev = path[k - 1];
                match (Some(prev) == absent, Some(st) == absent) {
                    (true, true) => {}
                    (true, false) | (false, true) => total += s.absent_cost.unwrap_or(0.0),
                    (false, false) => {
                        let t = prev.abs_diff(st);
                        total += match (t > s.max_step, s.jump_cost) {
                            (true, None) => return None,
                            (true, Some(j)) => j,
                            (false, j) => j.map_or(s.step_cost * t as f64, |j| (s.step_cost * t as f64).min(j)),
                        };
                    }
                }
            }
        }
        Some(total)
    }

    /// The least cost over every unrolled path, by enumeration.
    fn brute_force(cost: &Array2<f32>, s: &CircularPathSearch) -> f64 {
        let (n, states) = cost.dim();
        let e = s.seam_margin.min(n);
        let m = n + 2 * e;
        let mut best = f64::INFINITY;
        let mut path = vec![0usize; m];
        loop {
            if let Some(c) = path_cost(cost, s, &path, e) {
                best = best.min(c);
            }
            let mut i = 0;
            loop {
                if i == m {
                    return best;
                }
                path[i] += 1;
                if path[i] < states {
                    break;
                }
                path[i] = 0;
                i += 1;
            }
        }
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(200))]

        /// The search is exact over the unrolled rows, with and without an absent state,
        /// and its path obeys the step bound and reports its own cost.
        #[test]
        fn matches_brute_force(
            n in 1usize..5, states in 2usize..4, max_step in 1usize..3, margin in 0usize..2,
            lambda in 0.0f64..0.6, absent in proptest::option::of(0.0f64..1.0),
            jump in proptest::option::of(0.0f64..1.5),
            cells in proptest::collection::vec(-2.0f32..2.0, 16),
        ) {
            let cost = Array2::from_shape_fn((n, states), |(r, c)| cells[(r * states + c) % cells.len()]);
            let s = CircularPathSearch {
                max_step, step_cost: lambda, seam_margin: margin, absent_cost: absent, jump_cost: jump,
            };
            let p = s.solve(cost.view()).unwrap();
            let own = path_cost(&cost, &s, &p.unrolled, p.seam_margin).expect("path obeys the step bound");
            prop_assert!((own - p.total_cost).abs() < 1e-9, "reported {} vs {}", p.total_cost, own);
            let best = brute_force(&cost, &s);
            prop_assert!((p.total_cost - best).abs() < 1e-9, "dp {} vs brute force {}", p.total_cost, best);
            prop_assert_eq!(&p.states[..], &p.unrolled[p.seam_margin..p.seam_margin + n]);
            // The f32 search finds a path as cheap, up to f32 rounding of the sums.
            let q = s.solve_f32(cost.view()).unwrap();
            let own32 = path_cost(&cost, &s, &q.unrolled, q.seam_margin).expect("f32 path obeys the step bound");
            prop_assert!((own32 - best).abs() < 1e-4, "f32 path costs {} vs brute force {}", own32, best);
            prop_assert!((q.total_cost - own32).abs() < 1e-4, "f32 reported {} vs {}", q.total_cost, own32);
        }
    }

    /// A step wider than 255 states: the back-pointers must not truncate (they were `u8`
    /// in the first graph search).
    #[test]
    fn wide_steps_do_not_truncate() {
        let (n, states) = (12, 600);
        let mut cost = Array2::<f32>::ones((n, states));
        for r in 0..n {
            cost[[r, if r % 2 == 0 { 10 } else { 560 }]] = -10.0;
        }
        let s =
            CircularPathSearch { max_step: 550, step_cost: 0.0, seam_margin: 6, absent_cost: None, jump_cost: None };
        let p = s.solve(cost.view()).unwrap();
        let want: Vec<usize> = (0..n).map(|r| if r % 2 == 0 { 10 } else { 560 }).collect();
        assert_eq!(p.states, want);
    }

    #[test]
    fn absent_rows_and_forbidden_cells() {
        let mut cost = Array2::<f32>::from_elem((10, 6), 1.0);
        for r in 0..10 {
            cost[[r, 2]] = 0.0;
            cost[[r, 5]] = 0.5; // the absent column
        }
        for r in 4..7 {
            cost[[r, 2]] = f32::INFINITY;
            cost[[r, 5]] = -1.0;
        }
        let s =
            CircularPathSearch { max_step: 1, step_cost: 0.0, seam_margin: 5, absent_cost: Some(0.2), jump_cost: None };
        let p = s.solve(cost.view()).unwrap();
        let got = p.present(6);
        for (r, g) in got.iter().enumerate() {
            assert_eq!(*g, if (4..7).contains(&r) { None } else { Some(2) }, "row {r}");
        }
    }

    #[test]
    fn refuses_bad_tables_and_settings() {
        let ok = CircularPathSearch { max_step: 1, step_cost: 0.0, seam_margin: 2, absent_cost: None, jump_cost: None };
        assert!(matches!(ok.solve(Array2::<f32>::zeros((0, 3)).view()), Err(Error::InvalidParameter { .. })));
        let mut nan = Array2::<f32>::zeros((4, 3));
        nan[[2, 1]] = f32::NAN;
        match ok.solve(nan.view()) {
            Err(Error::NonFinite { index, .. }) => assert_eq!(index, vec![2, 1]),
            other => panic!("expected NonFinite, got {other:?}"),
        }
        let neg = CircularPathSearch { step_cost: -1.0, ..ok };
        assert!(matches!(neg.solve(Array2::<f32>::zeros((4, 3)).view()), Err(Error::InvalidParameter { .. })));
        let one_col = CircularPathSearch { absent_cost: Some(0.1), ..ok };
        assert!(CircularPathSearch { jump_cost: Some(-1.0), ..ok }.solve(Array2::<f32>::zeros((4, 3)).view()).is_err());
        assert!(
            CircularPathSearch { jump_cost: Some(f64::NAN), ..ok }.solve(Array2::<f32>::zeros((4, 3)).view()).is_err()
        );
        assert!(matches!(one_col.solve(Array2::<f32>::zeros((4, 1)).view()), Err(Error::InvalidParameter { .. })));
    }

    /// A surface that steps 40 states between two rows (a steep flank) is followed with a
    /// jump cost and cut off without one.
    #[test]
    fn jumps_follow_a_steep_flank() {
        let mut cost = Array2::<f32>::from_elem((32, 64), 1.0);
        for r in 0..32 {
            cost[[r, if r < 16 { 10 } else { 50 }]] = -2.0;
        }
        let base =
            CircularPathSearch { max_step: 2, step_cost: 0.05, seam_margin: 8, absent_cost: None, jump_cost: None };
        let jumped = CircularPathSearch { jump_cost: Some(1.0), ..base }.solve(cost.view()).unwrap();
        assert!(jumped.states[..16].iter().all(|&s| s == 10) && jumped.states[16..].iter().all(|&s| s == 50));
        let stepped = base.solve(cost.view()).unwrap();
        assert!(stepped.states.windows(2).all(|w| w[0].abs_diff(w[1]) <= 2));
        assert_ne!(stepped.states, jumped.states, "without jumps the flank cannot be followed");
    }

    /// Maximising a score is minimising its negation.
    #[test]
    fn solve_max_is_solve_of_the_negation() {
        let mut rng = crate::synth::Rng::new(9);
        let score = Array2::from_shape_fn((40, 7), |_| rng.range(-1.0, 1.0) as f32);
        let s = CircularPathSearch { max_step: 2, step_cost: 0.1, seam_margin: 10, absent_cost: None, jump_cost: None };
        let a = s.solve_max(score.view()).unwrap();
        let b = s.solve(score.mapv(|v| -v).view()).unwrap();
        assert_eq!(a, b);
        let mut inf = score.clone();
        inf[[3, 3]] = f32::INFINITY;
        assert!(matches!(s.solve_max(inf.view()), Err(Error::NonFinite { .. })));
    }

    /// A constant table has no information: the path sits at the middle state.
    #[test]
    fn featureless_table_gives_the_middle() {
        let s = CircularPathSearch { max_step: 1, step_cost: 0.0, seam_margin: 4, absent_cost: None, jump_cost: None };
        let p = s.solve(Array2::<f32>::zeros((8, 9)).view()).unwrap();
        assert!(p.states.iter().all(|&x| x == 4), "{:?}", p.states);
    }
}
