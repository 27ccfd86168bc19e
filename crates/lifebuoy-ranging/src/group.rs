//! Grouping one frame's body parts into person hypotheses, so that two people in the water
//! are located apart instead of being fused into one direction between them.
//!
//! The paper (Eq. 4, 6, 10) fuses every part of the frame into one person. Here the parts
//! are partitioned first, and Eq. 4, the vote, Eq. 6 and Eq. 10 then run inside each group
//! ([`FrameRanger::locate_persons`](crate::FrameRanger::locate_persons)).
//!
//! # The rule: single linkage on two conditions
//! Two body parts *i* and *j* are **linked** when both hold:
//! 1. **Close in the image, relative to their size.** The distance between their box
//!    centres, in pixels, is at most `body_extent_cm × (s_i + s_j) / 2`, where
//!    `s = w / W` is the part's scale in pixels per centimetre (its box diagonal w, Eq. 8,
//!    over its real size W, Table I). By Eq. 9 this scale is `a / (D − b)` at the part's
//!    own distance D (in pixels of the calibration resolution), so the bound is the image
//!    size of a person of extent `body_extent_cm` at the parts' range: near people are
//!    linked over more pixels than far ones.
//! 2. **Agreeing in range.** Their Eq. 9 distances differ by at most
//!    `range_tolerance.absolute + range_tolerance.relative × max(D_i, D_j)` (by default the
//!    vote's distance tolerance, 0.5 m + 20 %).
//!
//! The groups are the connected components of the "linked" graph (single linkage): a part
//! joins a person when it is linked to *any* part of that person, so a chain
//! hand – arm – face – arm – hand spanning more than one body extent stays one person.
//!
//! Guarantees (tested, also as properties):
//! - the partition does not depend on the order of the observations (the link test is
//!   symmetric in *i* and *j*, bit for bit, and components do not depend on visiting order);
//! - parts that are pairwise linked are never split;
//! - two sets of parts with no link between them are never merged.
//!
//! Classes that are not body parts (not in the real-size table) belong to no group.
//!
//! # A bound on the work
//! Single linkage compares every pair of parts. A frame with more than
//! [`GroupingConfig::max_parts`] body parts (128 by default; a scene of a few people has a
//! few dozen) is a detector gone wrong, not a crowd in the water: only its `max_parts`
//! most confident parts are grouped and the rest belong to no person, so such a frame costs
//! no more than a full one. (Measured before the bound: the paper's 4-head network with
//! random weights put thousands of boxes on one frame, and the grouping and tracking of that
//! frame took over a minute.)

use alloc::vec::Vec;

use crate::error::Result;
use crate::vote::Tolerance;

/// Parameters of the grouping rule (see the [module documentation](self)).
///
/// With the `serde` feature, a table of its fields (missing keys take the defaults; the
/// result is [validated](Self::validate)):
/// ```toml
/// body_extent_cm = 180.0
/// range_tolerance = { absolute = 0.5, relative = 0.2 }
/// max_parts = 128
/// ```
#[derive(Debug, Clone, Copy, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct GroupingConfig {
    /// The extent of one person in the water, cm: parts whose centres lie farther apart than
    /// this (at their range) are not linked directly. Default 180 cm, a body with an arm
    /// raised (the size `person` has in the real-size table). `0` links nothing: every part
    /// is its own person.
    pub body_extent_cm: f64,
    /// How far apart the Eq. 9 distances of two linked parts may be (default 0.5 m + 20 % of
    /// the larger, the vote's default distance tolerance).
    pub range_tolerance: Tolerance,
    /// At most this many body parts, the most confident, are grouped in one frame (default
    /// 128; see [the bound](self#a-bound-on-the-work)).
    pub max_parts: usize,
}

impl Default for GroupingConfig {
    fn default() -> Self {
        Self {
            body_extent_cm: crate::real_size::PERSON_REAL_SIZE_CM,
            range_tolerance: crate::vote::VoteConfig::default().distance_tolerance,
            max_parts: 128,
        }
    }
}

impl GroupingConfig {
    /// Checks that the extent and both tolerances are finite and ≥ 0.
    pub fn validate(&self) -> Result<()> {
        crate::error::require_non_negative("grouping.body_extent_cm", self.body_extent_cm)?;
        self.range_tolerance.validate([
            "grouping.range_tolerance.absolute",
            "grouping.range_tolerance.relative",
        ])
    }

    /// Whether parts `a` and `b` are linked (rule 1 and rule 2). Symmetric bit for bit.
    pub fn linked(&self, a: &PartGeometry, b: &PartGeometry) -> bool {
        let centre_gap_px = libm::hypot(
            a.centre_px[0] - b.centre_px[0],
            a.centre_px[1] - b.centre_px[1],
        );
        let scale_px_per_cm = (a.scale_px_per_cm() + b.scale_px_per_cm()) / 2.0;
        let range_gap_m = libm::fabs(a.distance_m - b.distance_m);
        let tolerance = self.range_tolerance;
        centre_gap_px <= self.body_extent_cm * scale_px_per_cm
            && range_gap_m
                <= tolerance.absolute + tolerance.relative * a.distance_m.max(b.distance_m)
    }
}

#[cfg(feature = "serde")]
crate::serde_support::deserialize_validated!(GroupingConfig as "GroupingConfig" via GroupingConfigFields {
    body_extent_cm: f64,
    range_tolerance: crate::vote::ToleranceFields,
    max_parts: usize,
});

/// What the grouping needs of one body part.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PartGeometry {
    /// Box centre `[x, y]`, px.
    pub centre_px: [f64; 2],
    /// Box diagonal w (Eq. 8), px.
    pub box_diagonal_px: f64,
    /// Real size W (Table I), cm.
    pub real_size_cm: f64,
    /// Eq. 9 distance, m.
    pub distance_m: f64,
}

impl PartGeometry {
    /// `w / W`, px per cm.
    fn scale_px_per_cm(&self) -> f64 {
        self.box_diagonal_px / self.real_size_cm
    }
}

/// Partitions `parts` (`None` = not a body part) into groups by the rule of `config`.
///
/// Returns one group index per input (`None` for the non-parts). Groups are numbered from 0
/// in the order of their first member, so that the first group holds the first body part.
pub fn group_parts(parts: &[Option<PartGeometry>], config: &GroupingConfig) -> Vec<Option<usize>> {
    // Union-find over the inputs; the representative of a set is its smallest index.
    let mut parent: Vec<usize> = (0..parts.len()).collect();
    fn root(parent: &mut [usize], mut i: usize) -> usize {
        while parent[i] != i {
            parent[i] = parent[parent[i]];
            i = parent[i];
        }
        i
    }
    for (i, a) in parts.iter().enumerate() {
        let Some(a) = a else { continue };
        for (j, b) in parts.iter().enumerate().skip(i + 1) {
            let Some(b) = b else { continue };
            if config.linked(a, b) {
                let (ri, rj) = (root(&mut parent, i), root(&mut parent, j));
                let (lo, hi) = (ri.min(rj), ri.max(rj));
                parent[hi] = lo;
            }
        }
    }
    let mut group_of_root: Vec<Option<usize>> = alloc::vec![None; parts.len()];
    let mut groups = 0;
    let mut labels = Vec::with_capacity(parts.len());
    for (i, part) in parts.iter().enumerate() {
        labels.push(part.map(|_| {
            let r = root(&mut parent, i);
            *group_of_root[r].get_or_insert_with(|| {
                groups += 1;
                groups - 1
            })
        }));
    }
    labels
}

#[cfg(test)]
mod tests {
    use super::*;
    use alloc::vec;
    use proptest::prelude::*;

    /// A face (W = 30 cm) at `x` px whose diagonal puts it at `distance_m` by Eq. 13.
    fn face(x: f64, distance_m: f64) -> Option<PartGeometry> {
        let w = 66.38 * 30.0 / (distance_m + 2.71);
        Some(PartGeometry {
            centre_px: [x, 500.0],
            box_diagonal_px: w,
            real_size_cm: 30.0,
            distance_m,
        })
    }

    #[test]
    fn link_bound_is_the_body_extent_at_the_parts_range() {
        let config = GroupingConfig::default();
        // At 8 m a face diagonal is 66.38 * 30 / 10.71 = 185.9 px, 6.197 px/cm, so a person
        // of 180 cm spans 1115.5 px.
        let scale = 66.38 / 10.71;
        let span = 180.0 * scale;
        assert!(config.linked(
            &face(100.0, 8.0).unwrap(),
            &face(100.0 + span - 1e-6, 8.0).unwrap()
        ));
        assert!(!config.linked(
            &face(100.0, 8.0).unwrap(),
            &face(100.0 + span + 1e-3, 8.0).unwrap()
        ));
        // Range: 0.5 + 0.2 * 10 = 2.5 m.
        assert!(config.linked(&face(500.0, 7.55).unwrap(), &face(500.0, 10.0).unwrap()));
        assert!(!config.linked(&face(500.0, 7.45).unwrap(), &face(500.0, 10.0).unwrap()));
    }

    #[test]
    fn two_people_apart_and_a_chain() {
        let config = GroupingConfig::default();
        // Person A: three parts around x = 300 at 8 m; person B at x = 1700, 8 m (1400 px
        // away, beyond 1115 px); one non-part in between.
        let parts = [
            face(300.0, 8.0),
            face(1700.0, 8.2),
            None,
            face(350.0, 8.1),
            face(1650.0, 7.9),
        ];
        assert_eq!(
            group_parts(&parts, &config),
            vec![Some(0), Some(1), None, Some(0), Some(1)]
        );
        // A chain: each neighbour within reach, the ends 2000 px apart: one person.
        let chain = [face(0.0, 8.0), face(1000.0, 8.0), face(2000.0, 8.0)];
        assert_eq!(group_parts(&chain, &config), vec![Some(0); 3]);
        // Same bearing, different range: two people one behind the other.
        let behind = [face(960.0, 6.0), face(960.0, 14.0)];
        assert_eq!(group_parts(&behind, &config), vec![Some(0), Some(1)]);
        // Extent 0 links nothing.
        let none = GroupingConfig {
            body_extent_cm: 0.0,
            ..config
        };
        assert_eq!(group_parts(&parts[..1], &none), vec![Some(0)]);
        assert_eq!(
            group_parts(&[face(300.0, 8.0), face(301.0, 8.0)], &none),
            vec![Some(0), Some(1)]
        );
        assert!(group_parts(&[], &config).is_empty());
    }

    #[test]
    fn bad_parameters_are_named() {
        let bad = GroupingConfig {
            body_extent_cm: f64::NAN,
            ..GroupingConfig::default()
        };
        assert!(matches!(
            bad.validate(),
            Err(crate::RangingError::InvalidParameter {
                name: "grouping.body_extent_cm",
                ..
            })
        ));
        let bad = GroupingConfig {
            range_tolerance: Tolerance {
                absolute: -1.0,
                relative: 0.2,
            },
            ..GroupingConfig::default()
        };
        assert!(bad.validate().is_err());
    }

    /// The partition as a canonical set of sets of original indices.
    fn partition(labels: &[Option<usize>], original: &[usize]) -> Vec<Vec<usize>> {
        let groups = labels.iter().flatten().max().map_or(0, |g| g + 1);
        let mut sets: Vec<Vec<usize>> = vec![Vec::new(); groups];
        for (label, &o) in labels.iter().zip(original) {
            if let Some(g) = label {
                sets[*g].push(o);
            }
        }
        sets.iter_mut().for_each(|s| s.sort_unstable());
        sets.sort();
        sets
    }

    fn any_part() -> impl Strategy<Value = Option<PartGeometry>> {
        prop_oneof![
            1 => Just(None),
            6 => (0.0..1920.0f64, 0.0..1080.0f64, 5.0..400.0f64, 10.0..80.0f64, 0.5..40.0f64).prop_map(
                |(x, y, w, size, d)| Some(PartGeometry {
                    centre_px: [x, y],
                    box_diagonal_px: w,
                    real_size_cm: size,
                    distance_m: d,
                })
            ),
        ]
    }

    /// One person by construction: 1-8 parts of Table I sizes within ±100 px and ±0.2 m of a
    /// centre at 2-30 m, so every pair is within the rule (gap ≤ 283 px against a bound of at
    /// least 180 × 66.38 / 32.91 = 363 px; range gap ≤ 0.4 m against ≥ 0.5 m).
    fn cluster() -> impl Strategy<Value = Vec<PartGeometry>> {
        (0.0..1920.0f64, 2.0..30.0f64).prop_flat_map(|(cx, d)| {
            proptest::collection::vec(
                (-100.0..100.0f64, -100.0..100.0f64, -0.2..0.2f64, 0..4usize),
                1..8,
            )
            .prop_map(move |offsets| {
                offsets
                    .into_iter()
                    .map(|(dx, dy, dd, k)| {
                        let size = [20.0, 30.0, 50.0, 70.0][k];
                        PartGeometry {
                            centre_px: [cx + dx, 500.0 + dy],
                            box_diagonal_px: 66.38 * size / (d + dd + 2.71),
                            real_size_cm: size,
                            distance_m: d + dd,
                        }
                    })
                    .collect()
            })
        })
    }

    proptest! {
        #[test]
        fn partition_does_not_depend_on_order(
            parts in proptest::collection::vec(any_part(), 0..16),
            seed in any::<u64>(),
        ) {
            let config = GroupingConfig::default();
            let original: Vec<usize> = (0..parts.len()).collect();
            let base = partition(&group_parts(&parts, &config), &original);
            // A seeded permutation (Fisher-Yates with a xorshift generator).
            let mut order = original.clone();
            let mut state = seed | 1;
            for i in (1..order.len()).rev() {
                state ^= state << 13;
                state ^= state >> 7;
                state ^= state << 17;
                order.swap(i, (state % (i as u64 + 1)) as usize);
            }
            let shuffled: Vec<_> = order.iter().map(|&i| parts[i]).collect();
            prop_assert_eq!(partition(&group_parts(&shuffled, &config), &order), base);
        }

        #[test]
        fn rule_abiding_person_is_never_split_and_unlinked_people_never_merge(
            a in cluster(),
            b in prop_oneof![cluster(), proptest::collection::vec(any_part(), 1..8)
                .prop_map(|v| v.into_iter().flatten().collect())],
        ) {
            let config = GroupingConfig::default();
            let pairwise = |s: &[PartGeometry]| {
                s.iter().all(|p| s.iter().all(|q| config.linked(p, q)))
            };
            let one: Vec<_> = a.iter().map(|p| Some(*p)).collect();
            prop_assert!(pairwise(&a), "the cluster strategy must obey the rule");
            {
                let labels = group_parts(&one, &config);
                prop_assert!(labels.iter().all(|l| *l == Some(0)), "{:?}", labels);
            }
            let cross_linked = a.iter().any(|p| b.iter().any(|q| config.linked(p, q)));
            if !cross_linked {
                let both: Vec<_> = a.iter().chain(&b).map(|p| Some(*p)).collect();
                let labels = group_parts(&both, &config);
                let (la, lb) = labels.split_at(a.len());
                prop_assert!(la.iter().all(|x| !lb.contains(x)), "{:?}", labels);
            }
        }
    }
}
