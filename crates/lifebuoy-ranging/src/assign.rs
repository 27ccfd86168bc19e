//! Minimum-cost assignment (the Hungarian method), for associating person tracks with the
//! persons of a frame ([`crate::track`]) and for the identity matching of tracking metrics.

use alloc::vec;
use alloc::vec::Vec;

use crate::error::{RangingError, Result};

/// Assigns rows to columns so that the sum of `costs[row * cols + col]` over the assigned
/// pairs is minimal, each row and each column used at most once, and as many pairs as
/// possible formed (`min(rows, cols)`).
///
/// Returns, per row, the column it got (`None` for the rows left over when there are more
/// rows than columns). Kuhn-Munkres with potentials (the shortest-augmenting-path form),
/// `O(min² · max)` for a `rows × cols` matrix.
///
/// Errors: [`RangingError::InvalidParameter`] named `costs` when `costs.len()` is not
/// `rows * cols` or a cost is not finite.
pub fn min_cost_assignment(costs: &[f64], rows: usize, cols: usize) -> Result<Vec<Option<usize>>> {
    if rows.checked_mul(cols) != Some(costs.len()) {
        return Err(RangingError::InvalidParameter {
            name: "costs",
            value: costs.len() as f64,
            expected: "rows * cols entries",
        });
    }
    if let Some(bad) = costs.iter().find(|c| !c.is_finite()) {
        return Err(RangingError::InvalidParameter {
            name: "costs",
            value: *bad,
            expected: "finite costs",
        });
    }
    if rows <= cols {
        Ok(assign_rows(|r, c| costs[r * cols + c], rows, cols))
    } else {
        // Solve the transpose (columns as rows) and invert the result.
        let by_col = assign_rows(|c, r| costs[r * cols + c], cols, rows);
        let mut by_row = vec![None; rows];
        for (c, r) in by_col.iter().enumerate() {
            if let Some(r) = r {
                by_row[*r] = Some(c);
            }
        }
        Ok(by_row)
    }
}

/// The algorithm for `n <= m`: every row gets a column.
fn assign_rows(cost: impl Fn(usize, usize) -> f64, n: usize, m: usize) -> Vec<Option<usize>> {
    // 1-based as in the classic formulation: index 0 is the virtual start column / row.
    let mut u = vec![0.0_f64; n + 1];
    let mut v = vec![0.0_f64; m + 1];
    let mut row_of_col = vec![0_usize; m + 1];
    let mut way = vec![0_usize; m + 1];
    for i in 1..=n {
        row_of_col[0] = i;
        let mut j0 = 0;
        let mut min_v = vec![f64::INFINITY; m + 1];
        let mut used = vec![false; m + 1];
        loop {
            used[j0] = true;
            let i0 = row_of_col[j0];
            let (mut delta, mut j1) = (f64::INFINITY, 0);
            for j in 1..=m {
                if !used[j] {
                    let reduced = cost(i0 - 1, j - 1) - u[i0] - v[j];
                    if reduced < min_v[j] {
                        min_v[j] = reduced;
                        way[j] = j0;
                    }
                    if min_v[j] < delta {
                        delta = min_v[j];
                        j1 = j;
                    }
                }
            }
            if j1 == 0 {
                // No free column left: impossible for n <= m with finite costs.
                break;
            }
            for j in 0..=m {
                if used[j] {
                    u[row_of_col[j]] += delta;
                    v[j] -= delta;
                } else {
                    min_v[j] -= delta;
                }
            }
            j0 = j1;
            if row_of_col[j0] == 0 {
                break;
            }
        }
        // Augment along the path back to the virtual column.
        while j0 != 0 {
            let j1 = way[j0];
            row_of_col[j0] = row_of_col[j1];
            j0 = j1;
        }
    }
    let mut col_of_row = vec![None; n];
    for (j, &i) in row_of_col.iter().enumerate().skip(1) {
        if i != 0 {
            col_of_row[i - 1] = Some(j - 1);
        }
    }
    col_of_row
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn total(costs: &[f64], cols: usize, a: &[Option<usize>]) -> f64 {
        a.iter()
            .enumerate()
            .filter_map(|(r, c)| c.map(|c| costs[r * cols + c]))
            .sum()
    }

    /// The minimum over every injective assignment of the smaller side, by brute force.
    fn brute_force(costs: &[f64], rows: usize, cols: usize) -> f64 {
        fn go(costs: &[f64], rows: usize, cols: usize, r: usize, used: &mut Vec<bool>) -> f64 {
            if r == rows {
                return 0.0;
            }
            let free = used.iter().filter(|u| !**u).count();
            let mut best = f64::INFINITY;
            if rows - r > free {
                // More rows left than columns: this row may stay unassigned.
                best = go(costs, rows, cols, r + 1, used);
            }
            for c in 0..cols {
                if !used[c] {
                    used[c] = true;
                    best = best.min(costs[r * cols + c] + go(costs, rows, cols, r + 1, used));
                    used[c] = false;
                }
            }
            best
        }
        go(costs, rows, cols, 0, &mut vec![false; cols])
    }

    #[test]
    fn classic_three_by_three() {
        let costs = [4.0, 1.0, 3.0, 2.0, 0.0, 5.0, 3.0, 2.0, 2.0];
        let a = min_cost_assignment(&costs, 3, 3).unwrap();
        assert_eq!(a, vec![Some(1), Some(0), Some(2)]);
        assert_eq!(total(&costs, 3, &a), 5.0);
    }

    #[test]
    fn rectangular_and_empty() {
        // Two tracks, three persons: the cheap pairs win, one person is left.
        let costs = [9.0, 1.0, 8.0, 7.0, 6.0, 0.5];
        assert_eq!(
            min_cost_assignment(&costs, 2, 3).unwrap(),
            vec![Some(1), Some(2)]
        );
        let t = [9.0, 7.0, 1.0, 6.0, 8.0, 0.5];
        assert_eq!(
            min_cost_assignment(&t, 3, 2).unwrap(),
            vec![None, Some(0), Some(1)]
        );
        assert_eq!(
            min_cost_assignment(&[], 0, 4).unwrap(),
            Vec::<Option<usize>>::new()
        );
        assert_eq!(min_cost_assignment(&[], 3, 0).unwrap(), vec![None; 3]);
        assert!(min_cost_assignment(&[1.0], 2, 2).is_err());
        assert!(min_cost_assignment(&[1.0, f64::NAN], 1, 2).is_err());
    }

    proptest! {
        #[test]
        fn optimal_against_brute_force(
            rows in 0..6usize,
            cols in 0..6usize,
            seed in proptest::collection::vec(-50.0..50.0f64, 36),
        ) {
            let costs: Vec<f64> = seed[..rows * cols].to_vec();
            let a = min_cost_assignment(&costs, rows, cols).unwrap();
            let assigned: Vec<usize> = a.iter().flatten().copied().collect();
            prop_assert_eq!(assigned.len(), rows.min(cols));
            let mut distinct = assigned.clone();
            distinct.sort_unstable();
            distinct.dedup();
            prop_assert_eq!(distinct.len(), assigned.len());
            let best = brute_force(&costs, rows, cols);
            prop_assert!((total(&costs, cols, &a) - best).abs() < 1e-9);
        }
    }
}
