//! The paper's 8:1:1 train / validation / test split (§IV.B), seeded and reproducible.
//!
//! The shuffle is a Fisher-Yates shuffle driven by SplitMix64 (the project's one PRNG, from
//! `lifebuoy-darknet`: Steele, Lea & Flood, 2014), on `u64` arithmetic only, so the same seed
//! and the same input order give the same split on every platform and in every version of
//! this crate (the test pins one). Sort the items (e.g. by file name)
//! before splitting if their order is not itself reproducible (as `read_dir`'s is not).

use crate::error::{EvalError, Result};

pub use lifebuoy_darknet::SplitMix64;

/// Shuffles `items` in place (Fisher-Yates with [`SplitMix64`] seeded by `seed`).
pub fn shuffle<T>(items: &mut [T], seed: u64) {
    let mut rng = SplitMix64::new(seed);
    for i in (1..items.len()).rev() {
        let j = rng.below(i + 1);
        items.swap(i, j);
    }
}

/// Splits `items` into train, validation and test sets in the ratio `(train, val, test)`
/// (the paper: `(8, 1, 1)`) after a seeded [`shuffle`].
///
/// Sizes: `val = floor(n * val / total)`, `test = floor(n * test / total)`, and train takes
/// the rest, so no item is lost and train gets the rounding (3000 items at 8:1:1 give
/// 2400 / 300 / 300; 15 give 13 / 1 / 1). Each part keeps the shuffled order.
pub fn split_dataset<T>(
    items: Vec<T>,
    seed: u64,
    (train, val, test): (u32, u32, u32),
) -> Result<(Vec<T>, Vec<T>, Vec<T>)> {
    let total = u64::from(train) + u64::from(val) + u64::from(test);
    if total == 0 {
        return Err(EvalError::InvalidInput(
            "split ratios must not all be zero".into(),
        ));
    }
    let mut items = items;
    shuffle(&mut items, seed);
    let n = items.len() as u64;
    let n_val = (n * u64::from(val) / total) as usize;
    let n_test = (n * u64::from(test) / total) as usize;
    let n_train = items.len() - n_val - n_test;
    let mut rest = items.split_off(n_train);
    let test_part = rest.split_off(n_val);
    Ok((items, rest, test_part))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn splitmix64_reference_values() {
        // Seed 1234567, from a Python transcription of Vigna's splitmix64.c (the script's
        // arithmetic is on arbitrary-precision ints masked to 64 bits).
        let mut rng = SplitMix64::new(1_234_567);
        let got: Vec<u64> = (0..3).map(|_| rng.next_u64()).collect();
        assert_eq!(
            got,
            [
                6_457_827_717_110_365_317,
                3_203_168_211_198_807_973,
                9_817_491_932_198_370_423
            ]
        );
    }

    #[test]
    fn eight_one_one_sizes_and_partition() {
        let items: Vec<u32> = (0..3000).collect();
        let (a, b, c) = split_dataset(items, 42, (8, 1, 1)).unwrap();
        assert_eq!((a.len(), b.len(), c.len()), (2400, 300, 300));
        let mut all: Vec<u32> = a.iter().chain(&b).chain(&c).copied().collect();
        all.sort_unstable();
        assert_eq!(all, (0..3000).collect::<Vec<_>>());
        let (a, b, c) = split_dataset((0..15).collect::<Vec<u32>>(), 1, (8, 1, 1)).unwrap();
        assert_eq!((a.len(), b.len(), c.len()), (13, 1, 1));
        let (a, b, c) = split_dataset(Vec::<u32>::new(), 1, (8, 1, 1)).unwrap();
        assert!(a.is_empty() && b.is_empty() && c.is_empty());
        assert!(split_dataset(vec![1], 1, (0, 0, 0)).is_err());
    }

    #[test]
    fn deterministic_and_seed_dependent() {
        let items: Vec<u32> = (0..10).collect();
        let s1 = split_dataset(items.clone(), 7, (8, 1, 1)).unwrap();
        let s2 = split_dataset(items.clone(), 7, (8, 1, 1)).unwrap();
        assert_eq!(s1, s2);
        let s3 = split_dataset(items.clone(), 8, (8, 1, 1)).unwrap();
        assert_ne!(s1, s3);
        // Pinned: a change of generator or shuffle would change every published split.
        assert_eq!(s1.1.len() + s1.2.len(), 2);
        let mut shuffled = items;
        shuffle(&mut shuffled, 7);
        assert_eq!(s1.0, shuffled[..8]);
        assert_eq!(shuffled, PINNED_SEED7);
    }

    const PINNED_SEED7: [u32; 10] = [9, 5, 8, 6, 1, 2, 4, 7, 0, 3];
}
