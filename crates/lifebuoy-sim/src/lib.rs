#![forbid(unsafe_code)]
#![cfg_attr(not(test), deny(clippy::unwrap_used, clippy::expect_used))]
#![cfg_attr(test, allow(clippy::unwrap_used, clippy::expect_used))]
#![warn(missing_docs)]
//! # lifebuoy-sim
//!
//! A scenario simulator for the rescue loop: people in the water at known positions (bobbing,
//! drifting with a current, hidden by waves), a lifebuoy that moves by its own commands
//! (closed loop), and a camera with the paper's 120° field of view that projects each
//! person's visible body parts to detector boxes, with noise, misses and false positives.
//!
//! Every frame is one line of `rescue --replay` input ([`SimFrame::to_replay_line`]): the
//! keys `frame`, `source`, `t_s`, `width`, `height`, `own_speed_mps` and `detections` (the
//! detect example's schema), plus `truth`, which the replay ignores and the tests score
//! tracks against.
//!
//! # A pinhole camera, and the ranging calibrated for it
//! The camera is a pinhole with the scenario's horizontal field of view (the paper's 120°):
//! focal length `f = (width / 2) / tan(fov / 2)` px (554 px at 1920 px). A part of real size W
//! (Table I) at range D gets the box diagonal `f·W / D` (its angular size; W in metres), its
//! centre the column `width/2 + f·tan θ` of its bearing θ, and its offsets on the body, `u`
//! and `v` cm, move it by `f·u / D` px. The paper's Eq. 13 (a = 66.38) does not describe such
//! a camera (it implies f ≈ 6640 px, a 16° field of view at 1920 px), so the pipeline must be
//! calibrated for it: [`Scenario::ranging_config`] gives Eq. 9 with `a = f / 100`, `b = 0` and
//! the pinhole bearing, with which a noise-free part ranges back to its true bearing and
//! distance exactly (tested). Every error in a scenario then comes from the noise, misses,
//! false parts and poses it asks for.
//!
//! # Frames and motion
//! World coordinates in metres: `x` north, `y` east; headings clockwise from north. Each
//! person drifts at a constant velocity; the lifebuoy turns towards the commanded relative
//! heading at up to [`Scenario::max_turn_rate_dps`] and runs at the commanded speed
//! ([`World::advance`]). A person's bearing is relative to the lifebuoy's heading, negative
//! = left, as the ranging's.
//!
//! ```
//! use lifebuoy_sim::{Scenario, World};
//!
//! let mut world = World::new(Scenario::builtin("one_person").unwrap()).unwrap();
//! let frame = world.observe();
//! assert_eq!(frame.truth.len(), 1);
//! assert!(!frame.detections.is_empty());
//! world.advance(2.0, Some(frame.truth[0].bearing_deg));
//! ```

use lifebuoy_ranging::{BearingModel, Calibration, Camera, RangingConfig, TABLE_I_CM};
use serde::{Deserialize, Serialize};

/// What can be wrong with a scenario.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SimError {
    /// A scenario parameter is out of range.
    #[error("scenario `{scenario}`: {what}")]
    InvalidScenario {
        /// The scenario's name.
        scenario: String,
        /// What is wrong, naming the field.
        what: String,
    },
}

/// How a person floats, which decides the parts a camera sees (and their places on the
/// body, in cm from the head, `u` right and `v` down, with the per-frame probability that
/// the detector finds each).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Pose {
    /// Upright with the arms raised (the instinctive drowning response): face, both arms,
    /// both hands.
    Upright,
    /// Face down: back and arms.
    FaceDown,
    /// In a lifejacket: face (or its side) and the jacket.
    Lifejacket,
}

impl Pose {
    /// `(class index in Table I, u cm, v cm, probability of detection, base confidence)`.
    fn parts(self) -> &'static [(usize, f64, f64, f64, f64)] {
        match self {
            Self::Upright => &[
                (0, 0.0, 0.0, 0.95, 0.85),
                (2, -40.0, -30.0, 0.8, 0.7),
                (2, 40.0, -30.0, 0.8, 0.7),
                (3, -50.0, -75.0, 0.6, 0.6),
                (3, 50.0, -75.0, 0.6, 0.6),
            ],
            Self::FaceDown => &[
                (4, 0.0, 20.0, 0.95, 0.8),
                (2, -55.0, 0.0, 0.7, 0.6),
                (2, 55.0, 0.0, 0.7, 0.6),
            ],
            Self::Lifejacket => &[(1, 0.0, 0.0, 0.9, 0.8), (5, 0.0, 45.0, 0.95, 0.85)],
        }
    }
}

/// One person in the water.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Person {
    /// Ground-truth identity.
    pub id: u64,
    /// Position at t = 0, `[north, east]` m.
    pub position_m: [f64; 2],
    /// Drift (current, swimming), `[north, east]` m/s.
    pub velocity_mps: [f64; 2],
    /// The pose.
    pub pose: Pose,
    /// Vertical bobbing amplitude in the image, cm on the body (moves the boxes).
    pub bob_cm: f64,
    /// Time intervals `[from_s, to_s)` in which a wave hides the person completely.
    pub hidden: Vec<[f64; 2]>,
}

/// Something on the water the detector takes for a body part (the paper's Fig. 10: a yellow
/// lifebuoy taken for an arm).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FalsePart {
    /// Class index in Table I.
    pub class_id: usize,
    /// Position, `[north, east]` m (fixed on the water).
    pub position_m: [f64; 2],
    /// Detection confidence.
    pub confidence: f64,
    /// Time interval `[from_s, to_s)` in which it is detected.
    pub during_s: [f64; 2],
}

/// Detector noise.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Noise {
    /// Relative standard deviation of a box's diagonal (ranging error ≈ this).
    pub size_fraction: f64,
    /// Standard deviation of a box centre, px.
    pub centre_px: f64,
    /// Half-width of the uniform noise on the confidence.
    pub confidence: f64,
    /// Per frame, the probability of one false part at a random place.
    pub clutter_per_frame: f64,
    /// The random generator's seed.
    pub seed: u64,
}

impl Default for Noise {
    fn default() -> Self {
        Self {
            size_fraction: 0.05,
            centre_px: 1.0,
            confidence: 0.08,
            clutter_per_frame: 0.0,
            seed: 1,
        }
    }
}

/// A whole scenario.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Scenario {
    /// Its name (the `source` of the replay lines).
    pub name: String,
    /// Frame rate, frames/s.
    pub fps: f64,
    /// Length, s.
    pub duration_s: f64,
    /// Horizontal field of view, degrees (paper: 120).
    pub fov_deg: f64,
    /// Frame size, px.
    pub width_px: u32,
    /// Frame height, px.
    pub height_px: u32,
    /// The lifebuoy's start, `[north, east]` m, heading north.
    pub lifebuoy_m: [f64; 2],
    /// Its initial heading, degrees clockwise from north.
    pub heading_deg: f64,
    /// The fastest it turns, deg/s.
    pub max_turn_rate_dps: f64,
    /// The people.
    pub persons: Vec<Person>,
    /// Things taken for body parts.
    pub false_parts: Vec<FalsePart>,
    /// Detector noise.
    pub noise: Noise,
}

impl Scenario {
    fn base(name: &str, persons: Vec<Person>) -> Self {
        Self {
            name: name.into(),
            fps: 10.0,
            duration_s: 20.0,
            fov_deg: 120.0,
            width_px: 1920,
            height_px: 1080,
            lifebuoy_m: [0.0, 0.0],
            heading_deg: 0.0,
            max_turn_rate_dps: 45.0,
            persons,
            false_parts: Vec::new(),
            noise: Noise::default(),
        }
    }

    /// The names of the [built-in scenarios](Self::builtin).
    pub const BUILTIN: [&'static str; 7] = [
        "one_person",
        "two_far_apart",
        "two_crossing",
        "crossing_same_range",
        "occluded",
        "false_positives",
        "drifting_out_of_view",
    ];

    /// A built-in scenario by name (see [`Scenario::BUILTIN`]):
    /// - `one_person`: one person 15 m ahead, 20° right;
    /// - `two_far_apart`: two people 60° apart, at 12 m and 18 m;
    /// - `two_crossing`: a person at 9 m and one at 16 m who drift across each other's
    ///   bearing;
    /// - `crossing_same_range`: two people 40° apart at 14 m and 14.5 m swimming towards each
    ///   other across the bow while the lifebuoy runs straight (no turning);
    /// - `occluded`: one person hidden by a wave for 1 s, twice;
    /// - `false_positives`: one person, a yellow buoy taken for an arm (Fig. 10) and random
    ///   clutter;
    /// - `drifting_out_of_view`: a person far to the side drifting out of the field of view
    ///   while the lifebuoy runs straight (no turn possible).
    pub fn builtin(name: &str) -> Option<Self> {
        let person = |id, north: f64, east: f64| Person {
            id,
            position_m: [north, east],
            velocity_mps: [0.0, 0.0],
            pose: Pose::Upright,
            bob_cm: 10.0,
            hidden: Vec::new(),
        };
        // The lifebuoy starts at the origin heading north, so a world position at a bearing
        // and range is `relative`'s `[ahead, right]`.
        let at_bearing = |id, range: f64, bearing_deg: f64| {
            let [north, east] = relative(bearing_deg, range);
            person(id, north, east)
        };
        Some(match name {
            "one_person" => Self::base(name, vec![at_bearing(1, 15.0, 20.0)]),
            "two_far_apart" => {
                let mut s = Self::base(
                    name,
                    vec![at_bearing(1, 12.0, -30.0), at_bearing(2, 18.0, 30.0)],
                );
                s.persons[1].pose = Pose::Lifejacket;
                s
            }
            "two_crossing" => {
                let mut near = at_bearing(1, 9.0, -25.0);
                near.velocity_mps = [0.0, 0.8];
                let mut far = at_bearing(2, 16.0, 25.0);
                far.velocity_mps = [0.0, -1.2];
                far.pose = Pose::FaceDown;
                let mut s = Self::base(name, vec![near, far]);
                s.max_turn_rate_dps = 20.0;
                s.duration_s = 12.0;
                s
            }
            "crossing_same_range" => {
                let mut a = at_bearing(1, 14.0, -20.0);
                a.velocity_mps = [0.0, 1.0];
                let mut b = at_bearing(2, 14.5, 20.0);
                b.velocity_mps = [0.0, -1.0];
                b.pose = Pose::Lifejacket;
                let mut s = Self::base(name, vec![a, b]);
                s.max_turn_rate_dps = 0.0;
                s.duration_s = 10.0;
                s
            }
            "occluded" => {
                let mut p = at_bearing(1, 16.0, -15.0);
                p.hidden = vec![[2.0, 3.0], [5.0, 6.0]];
                Self::base(name, vec![p])
            }
            "false_positives" => {
                let mut s = Self::base(name, vec![at_bearing(1, 14.0, 10.0)]);
                // A yellow buoy 6 m away, 35 deg left, taken for an arm the whole time.
                s.false_parts.push(FalsePart {
                    class_id: 2,
                    position_m: relative(-35.0, 6.0),
                    confidence: 0.62,
                    during_s: [0.0, 1e9],
                });
                s.noise.clutter_per_frame = 0.3;
                s
            }
            "drifting_out_of_view" => {
                let mut p = at_bearing(1, 12.0, 50.0);
                p.velocity_mps = [0.0, 1.5];
                let mut s = Self::base(name, vec![p]);
                s.max_turn_rate_dps = 0.0;
                s.duration_s = 8.0;
                s
            }
            _ => return None,
        })
    }

    /// The camera's focal length, px.
    pub fn focal_length_px(&self) -> f64 {
        f64::from(self.width_px) / 2.0 / libm::tan((self.fov_deg / 2.0).to_radians())
    }

    /// `base` with this scenario's camera, the pinhole bearing and Eq. 9 calibrated for the
    /// camera (`a = f / 100` m·px/cm, `b = 0`, at the frame's resolution).
    pub fn ranging_config(&self, base: RangingConfig) -> RangingConfig {
        RangingConfig {
            camera: Camera {
                fov_deg: self.fov_deg,
                width_px: self.width_px,
                height_px: self.height_px,
            },
            bearing_model: BearingModel::Pinhole,
            calibration: Calibration {
                a: self.focal_length_px() / 100.0,
                b: 0.0,
                reference_width_px: self.width_px,
                reference_height_px: self.height_px,
            },
            ..base
        }
    }

    /// Checks the parameters.
    pub fn validate(&self) -> Result<(), SimError> {
        let bad = |what: String| {
            Err(SimError::InvalidScenario {
                scenario: self.name.clone(),
                what,
            })
        };
        let positive = [
            ("fps", self.fps),
            ("duration_s", self.duration_s),
            ("fov_deg", self.fov_deg),
        ];
        for (key, v) in positive {
            if !(v.is_finite() && v > 0.0) {
                return bad(format!("{key} = {v} must be finite and > 0"));
            }
        }
        if self.fov_deg >= 180.0 || self.width_px == 0 || self.height_px == 0 {
            return bad("the camera needs a field of view below 180 deg and a size".into());
        }
        if !(self.max_turn_rate_dps.is_finite() && self.max_turn_rate_dps >= 0.0) {
            return bad(format!("max_turn_rate_dps = {}", self.max_turn_rate_dps));
        }
        for p in &self.persons {
            let finite = p
                .position_m
                .iter()
                .chain(&p.velocity_mps)
                .all(|v| v.is_finite());
            if !finite || !p.bob_cm.is_finite() {
                return bad(format!("person {}: non-finite position or motion", p.id));
            }
        }
        for f in &self.false_parts {
            if f.class_id >= TABLE_I_CM.len() || !(0.0..=1.0).contains(&f.confidence) {
                return bad(format!(
                    "false part: class {} / confidence {}",
                    f.class_id, f.confidence
                ));
            }
        }
        let n = self.noise;
        if ![n.size_fraction, n.centre_px, n.confidence]
            .iter()
            .all(|v| v.is_finite() && *v >= 0.0)
            || !(0.0..=1.0).contains(&n.clutter_per_frame)
        {
            return bad("noise parameters must be finite and >= 0".into());
        }
        Ok(())
    }
}

/// One detection, in the detect example's JSON schema.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimDetection {
    /// Class index (Table I order, as `cfg/lifebuoy.names`).
    pub class_id: usize,
    /// Class name.
    pub class_name: String,
    /// Confidence.
    pub confidence: f64,
    /// `[xmin, ymin, xmax, ymax]`, px.
    pub bbox: [f64; 4],
}

/// Where a person truly is in a frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TruthPerson {
    /// The person's id.
    pub id: u64,
    /// Whether the camera sees them (in the field of view and not hidden by a wave).
    pub visible: bool,
    /// True bearing from the lifebuoy's heading, degrees, negative = left.
    pub bearing_deg: f64,
    /// True distance, m.
    pub distance_m: f64,
    /// True position in the lifebuoy's frame, `[ahead, right]` m.
    pub relative_m: [f64; 2],
    /// The indices of their detections in this frame.
    pub detections: Vec<usize>,
}

/// One simulated frame.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SimFrame {
    /// Index from 0.
    pub frame: u64,
    /// The scenario's name.
    pub source: String,
    /// Time, s.
    pub t_s: f64,
    /// Frame size, px.
    pub width: u32,
    /// Frame height, px.
    pub height: u32,
    /// The lifebuoy's speed over the last interval, m/s.
    pub own_speed_mps: f64,
    /// The detector's output.
    pub detections: Vec<SimDetection>,
    /// Ground truth (ignored by `--replay`).
    pub truth: Vec<TruthPerson>,
}

impl SimFrame {
    /// The frame as one line of `rescue --replay` input (no newline).
    pub fn to_replay_line(&self) -> String {
        serde_json::to_string(self).unwrap_or_default()
    }
}

/// `[bearing_deg, distance_m]` of a point `[ahead, right]` m (bearing negative = left).
///
/// Like all of this crate's trigonometry it goes through `libm` (pure Rust), so a scenario
/// gives the same numbers on every platform (the committed tracking fixtures rely on it).
pub fn polar(relative_m: [f64; 2]) -> [f64; 2] {
    [
        libm::atan2(relative_m[1], relative_m[0]).to_degrees(),
        libm::hypot(relative_m[0], relative_m[1]),
    ]
}

/// `[ahead, right]` m of a bearing (degrees, negative = left) and a distance (m): the
/// inverse of [`polar`].
pub fn relative(bearing_deg: f64, distance_m: f64) -> [f64; 2] {
    let (s, c) = libm::sincos(bearing_deg.to_radians());
    [distance_m * c, distance_m * s]
}

/// A deterministic generator (SplitMix64) with uniform and normal draws.
#[derive(Debug, Clone)]
struct Rng(u64);

impl Rng {
    fn next_u64(&mut self) -> u64 {
        self.0 = self.0.wrapping_add(0x9E37_79B9_7F4A_7C15);
        let mut z = self.0;
        z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
        z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
        z ^ (z >> 31)
    }

    /// Uniform in [0, 1).
    fn uniform(&mut self) -> f64 {
        (self.next_u64() >> 11) as f64 / (1u64 << 53) as f64
    }

    /// Standard normal (Box-Muller).
    fn normal(&mut self) -> f64 {
        let u1 = self.uniform().max(1e-300);
        let u2 = self.uniform();
        libm::sqrt(-2.0 * libm::log(u1)) * libm::cos(std::f64::consts::TAU * u2)
    }
}

/// The simulation: call [`observe`](Self::observe) for a frame, feed its line to the rescue
/// loop, and [`advance`](Self::advance) with the command it gave.
#[derive(Debug, Clone)]
pub struct World {
    scenario: Scenario,
    focal_length_px: f64,
    rng: Rng,
    frame: u64,
    lifebuoy_m: [f64; 2],
    heading_deg: f64,
    speed_mps: f64,
}

impl World {
    /// Validates the scenario and places everything at t = 0.
    pub fn new(scenario: Scenario) -> Result<Self, SimError> {
        scenario.validate()?;
        Ok(Self {
            rng: Rng(scenario.noise.seed),
            focal_length_px: scenario.focal_length_px(),
            frame: 0,
            lifebuoy_m: scenario.lifebuoy_m,
            heading_deg: scenario.heading_deg,
            speed_mps: 0.0,
            scenario,
        })
    }

    /// The scenario.
    pub fn scenario(&self) -> &Scenario {
        &self.scenario
    }

    /// The current time, s.
    pub fn t_s(&self) -> f64 {
        self.frame as f64 / self.scenario.fps
    }

    /// Whether the scenario's duration has been simulated.
    pub fn done(&self) -> bool {
        self.t_s() >= self.scenario.duration_s
    }

    /// The lifebuoy's position, `[north, east]` m.
    pub fn lifebuoy_m(&self) -> [f64; 2] {
        self.lifebuoy_m
    }

    /// A person's position now, `[north, east]` m.
    pub fn person_m(&self, person: &Person) -> [f64; 2] {
        let t = self.t_s();
        [
            person.position_m[0] + person.velocity_mps[0] * t,
            person.position_m[1] + person.velocity_mps[1] * t,
        ]
    }

    /// `[ahead, right]` of a world point from the lifebuoy, m.
    fn relative_m(&self, point: [f64; 2]) -> [f64; 2] {
        let (dn, de) = (point[0] - self.lifebuoy_m[0], point[1] - self.lifebuoy_m[1]);
        let (s, c) = libm::sincos(self.heading_deg.to_radians());
        [dn * c + de * s, -dn * s + de * c]
    }

    /// The box of a part of real size `size_cm` at `relative_m`, offset by `(u, v)` cm on
    /// the body; `None` outside the field of view. Noise-free.
    fn project(
        &self,
        relative_m: [f64; 2],
        size_cm: f64,
        u_cm: f64,
        v_cm: f64,
    ) -> Option<[f64; 4]> {
        let s = &self.scenario;
        let [bearing_deg, distance_m] = polar(relative_m);
        if relative_m[0] <= 0.3 || bearing_deg.abs() >= s.fov_deg / 2.0 {
            return None;
        }
        let width = f64::from(s.width_px);
        let f = self.focal_length_px;
        let px_per_cm = f / (100.0 * distance_m);
        let diagonal_px = size_cm * px_per_cm;
        let cx = width / 2.0 + f * libm::tan(bearing_deg.to_radians()) + u_cm * px_per_cm;
        let cy = f64::from(s.height_px) * 0.55 + v_cm * px_per_cm;
        if !(0.0..width).contains(&cx) {
            return None;
        }
        let (w, h) = (0.6 * diagonal_px, 0.8 * diagonal_px);
        Some([cx - w / 2.0, cy - h / 2.0, cx + w / 2.0, cy + h / 2.0])
    }

    /// A detection from a noise-free box: size and centre noise, confidence noise.
    fn detect(&mut self, class_id: usize, bbox: [f64; 4], confidence: f64) -> SimDetection {
        let n = self.scenario.noise;
        let scale = (1.0 + n.size_fraction * self.rng.normal()).max(0.2);
        let (dx, dy) = (
            n.centre_px * self.rng.normal(),
            n.centre_px * self.rng.normal(),
        );
        let (cx, cy) = (
            (bbox[0] + bbox[2]) / 2.0 + dx,
            (bbox[1] + bbox[3]) / 2.0 + dy,
        );
        let (hw, hh) = (
            (bbox[2] - bbox[0]) * scale / 2.0,
            (bbox[3] - bbox[1]) * scale / 2.0,
        );
        let jitter = n.confidence * (2.0 * self.rng.uniform() - 1.0);
        SimDetection {
            class_id,
            class_name: TABLE_I_CM[class_id].0.into(),
            confidence: (confidence + jitter).clamp(0.26, 0.99),
            bbox: [cx - hw, cy - hh, cx + hw, cy + hh],
        }
    }

    /// The frame at the current time: every visible part of every person (each found with
    /// its pose's probability), the false parts, and clutter.
    pub fn observe(&mut self) -> SimFrame {
        let t_s = self.t_s();
        let mut detections = Vec::new();
        let mut truth = Vec::new();
        let persons = self.scenario.persons.clone();
        for person in &persons {
            let relative_m = self.relative_m(self.person_m(person));
            let hidden = person.hidden.iter().any(|&[a, b]| (a..b).contains(&t_s));
            let bob_cm = person.bob_cm * libm::sin(t_s * 1.7 + person.id as f64);
            let mut indices = Vec::new();
            let mut in_view = false;
            for &(class_id, u, v, p_detect, confidence) in person.pose.parts() {
                let Some(bbox) = self.project(relative_m, TABLE_I_CM[class_id].1, u, v + bob_cm)
                else {
                    continue;
                };
                in_view = true;
                // Draw both numbers every time, so that a miss does not shift the sequence.
                let found = self.rng.uniform() < p_detect;
                let detection = self.detect(class_id, bbox, confidence);
                if found && !hidden {
                    indices.push(detections.len());
                    detections.push(detection);
                }
            }
            let [bearing_deg, distance_m] = polar(relative_m);
            truth.push(TruthPerson {
                id: person.id,
                visible: in_view && !hidden,
                bearing_deg,
                distance_m,
                relative_m,
                detections: indices,
            });
        }
        for part in self.scenario.false_parts.clone() {
            if (part.during_s[0]..part.during_s[1]).contains(&t_s) {
                let relative_m = self.relative_m(part.position_m);
                if let Some(bbox) = self.project(relative_m, TABLE_I_CM[part.class_id].1, 0.0, 0.0)
                {
                    detections.push(self.detect(part.class_id, bbox, part.confidence));
                }
            }
        }
        if self.rng.uniform() < self.scenario.noise.clutter_per_frame {
            // A small hand or arm at a random place and range: foam, a bird, a glint.
            let class_id = if self.rng.uniform() < 0.5 { 2 } else { 3 };
            let bearing = (self.rng.uniform() - 0.5) * self.scenario.fov_deg * 0.9;
            let range = 3.0 + 30.0 * self.rng.uniform();
            if let Some(bbox) =
                self.project(relative(bearing, range), TABLE_I_CM[class_id].1, 0.0, 0.0)
            {
                let confidence = 0.3 + 0.4 * self.rng.uniform();
                detections.push(self.detect(class_id, bbox, confidence));
            }
        }
        SimFrame {
            frame: self.frame,
            source: self.scenario.name.clone(),
            t_s,
            width: self.scenario.width_px,
            height: self.scenario.height_px,
            own_speed_mps: self.speed_mps,
            detections,
            truth,
        }
    }

    /// One frame interval under a command: the lifebuoy turns towards `heading_deg`
    /// (relative, negative = left; `None` holds the course) at up to the scenario's turn
    /// rate, and runs at `speed_mps`. Non-finite commands count as 0 / `None`.
    pub fn advance(&mut self, speed_mps: f64, heading_deg: Option<f64>) {
        let dt = 1.0 / self.scenario.fps;
        let max_turn = self.scenario.max_turn_rate_dps * dt;
        if let Some(h) = heading_deg.filter(|h| h.is_finite()) {
            self.heading_deg += h.clamp(-max_turn, max_turn);
        }
        self.speed_mps = if speed_mps.is_finite() {
            speed_mps
        } else {
            0.0
        };
        let (s, c) = libm::sincos(self.heading_deg.to_radians());
        self.lifebuoy_m[0] += self.speed_mps * dt * c;
        self.lifebuoy_m[1] += self.speed_mps * dt * s;
        self.frame += 1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lifebuoy_ranging::{BBox, FrameRanger, PartObservation, RangingConfig};

    #[test]
    fn noise_free_parts_range_back_to_the_truth() {
        let mut scenario = Scenario::builtin("one_person").unwrap();
        scenario.noise = Noise {
            size_fraction: 0.0,
            centre_px: 0.0,
            confidence: 0.0,
            ..Noise::default()
        };
        let mut world = World::new(scenario).unwrap();
        let frame = world.observe();
        let config = world.scenario().ranging_config(RangingConfig::default());
        let ranger = FrameRanger::try_new(config).unwrap();
        let truth = &frame.truth[0];
        assert!(
            truth.visible
                && (truth.bearing_deg - 20.0).abs() < 1e-9
                && (truth.distance_m - 15.0).abs() < 1e-9
        );
        let face = &frame.detections[truth.detections[0]];
        assert_eq!(face.class_name, "face");
        let b = face.bbox;
        let m = ranger
            .locate(&[PartObservation::new(
                "face",
                BBox::new(b[0], b[1], b[2], b[3]),
                face.confidence,
            )])
            .unwrap();
        assert!((m.bearing_deg.unwrap() - 20.0).abs() < 1e-9, "{m:?}");
        assert!((m.distance_m.unwrap() - 15.0).abs() < 1e-9, "{m:?}");
    }

    #[test]
    fn the_lifebuoy_moves_by_its_commands() {
        let mut world = World::new(Scenario::builtin("one_person").unwrap()).unwrap();
        // Turn right by 20 deg at 45 deg/s (0.5 s at 10 fps), then run straight at 2 m/s.
        for _ in 0..5 {
            let frame = world.observe();
            world.advance(0.0, Some(frame.truth[0].bearing_deg));
        }
        let frame = world.observe();
        assert!(
            frame.truth[0].bearing_deg.abs() < 1e-9,
            "{:?}",
            frame.truth[0]
        );
        for _ in 0..10 {
            world.advance(2.0, Some(0.0));
        }
        let frame = world.observe();
        assert!((frame.truth[0].distance_m - 13.0).abs() < 1e-9);
        assert_eq!(frame.own_speed_mps, 2.0);
        assert_eq!(frame.frame, 15);
    }

    #[test]
    fn waves_hide_and_the_view_ends_at_the_fov() {
        let mut world = World::new(Scenario::builtin("occluded").unwrap()).unwrap();
        for _ in 0..20 {
            world.advance(0.0, None);
        }
        let frame = world.observe(); // t = 2.0 s, inside [2, 3)
        assert!(!frame.truth[0].visible && frame.detections.is_empty());
        let mut world = World::new(Scenario::builtin("drifting_out_of_view").unwrap()).unwrap();
        let mut last_visible = true;
        while !world.done() {
            let frame = world.observe();
            last_visible = frame.truth[0].visible;
            world.advance(0.0, None);
        }
        assert!(!last_visible, "the person must leave the 120 deg view");
    }

    #[test]
    fn replay_lines_are_deterministic_and_bad_scenarios_are_named() {
        let lines = |name| {
            let mut world = World::new(Scenario::builtin(name).unwrap()).unwrap();
            (0..30)
                .map(|_| {
                    let line = world.observe().to_replay_line();
                    world.advance(1.0, Some(1.0));
                    line
                })
                .collect::<Vec<_>>()
        };
        assert_eq!(lines("false_positives"), lines("false_positives"));
        let first: serde_json::Value = serde_json::from_str(&lines("two_crossing")[0]).unwrap();
        for key in [
            "t_s",
            "width",
            "height",
            "own_speed_mps",
            "detections",
            "truth",
        ] {
            assert!(first.get(key).is_some(), "{key}");
        }
        for name in Scenario::BUILTIN {
            assert!(
                World::new(Scenario::builtin(name).unwrap()).is_ok(),
                "{name}"
            );
        }
        let mut bad = Scenario::builtin("one_person").unwrap();
        bad.fps = 0.0;
        let e = World::new(bad).unwrap_err().to_string();
        assert!(e.contains("one_person") && e.contains("fps"), "{e}");
        assert!(Scenario::builtin("nope").is_none());
    }
}
