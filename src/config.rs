//! [`PipelineConfig`] as data: TOML or JSON files, every key checked.
//!
//! A file holds any subset of the keys of `cfg/pipeline.toml` (the complete, commented example
//! of this repository); a missing key takes the default, an unknown key or an out-of-range
//! value is an error naming the key's full path (`ranging.camera.fov_deg`). Values are
//! validated as they are read, so a config that loads also builds a pipeline (except for the
//! model-dependent parts: the class names of `ranging.real_sizes` are matched against the
//! model's names when frames are ranged).

use std::path::Path;

use serde::de::{self, Deserializer, MapAccess, Visitor};
use serde::{Deserialize, Serialize, Serializer};

use crate::error::{Error, Result};
use crate::pipeline::{NmsChoice, PipelineConfig};

/// The formats a config file may be in, chosen by its extension.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ConfigFormat {
    /// `.toml`.
    Toml,
    /// `.json`.
    Json,
}

impl PipelineConfig {
    /// Checks the settings that no nested type checks on its own: the detection threshold
    /// (`detect.thresh` in [0, 1)) and the NMS overlap threshold (`nms_threshold` in [0, 1]).
    /// The nested configurations (ranging, temporal, speed, a custom NMS method) validate
    /// themselves when read from a file and when a pipeline is built.
    pub fn validate(&self) -> Result<()> {
        let t = self.detect.thresh;
        if !(t.is_finite() && (0.0..1.0).contains(&t)) {
            return Err(Error::Config(format!(
                "detect.thresh: {t} is outside [0, 1)"
            )));
        }
        let n = self.nms_threshold;
        if !(n.is_finite() && (0.0..=1.0).contains(&n)) {
            return Err(Error::Config(format!(
                "nms_threshold: {n} is outside [0, 1]"
            )));
        }
        self.live.validate()
    }

    /// Parses a TOML document (see the module docs).
    pub fn from_toml_str(text: &str) -> Result<Self> {
        let deserializer = toml::Deserializer::parse(text)
            .map_err(|e| Error::Config(format!("invalid TOML: {}", e.message())))?;
        Self::from_deserializer(deserializer)
    }

    /// Parses a JSON document (see the module docs).
    pub fn from_json_str(text: &str) -> Result<Self> {
        let mut deserializer = serde_json::Deserializer::from_str(text);
        let config = Self::from_deserializer(&mut deserializer)?;
        deserializer
            .end()
            .map_err(|e| Error::Config(format!("invalid JSON: {e}")))?;
        Ok(config)
    }

    /// Reads a `.toml` or `.json` file; errors name the file and the key.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self> {
        let path = path.as_ref();
        let format = match path.extension().and_then(|e| e.to_str()) {
            Some(e) if e.eq_ignore_ascii_case("toml") => ConfigFormat::Toml,
            Some(e) if e.eq_ignore_ascii_case("json") => ConfigFormat::Json,
            _ => {
                return Err(Error::Config(format!(
                    "{}: a config file must be .toml or .json",
                    path.display()
                )));
            }
        };
        let text = std::fs::read_to_string(path).map_err(|source| Error::Io {
            path: path.into(),
            source,
        })?;
        let parsed = match format {
            ConfigFormat::Toml => Self::from_toml_str(&text),
            ConfigFormat::Json => Self::from_json_str(&text),
        };
        parsed.map_err(|e| match e {
            Error::Config(message) => Error::Config(format!("{}: {message}", path.display())),
            other => other,
        })
    }

    /// The settings as a TOML document, which [`from_toml_str`](Self::from_toml_str) reads
    /// back to an equal config.
    pub fn to_toml_string(&self) -> Result<String> {
        toml::to_string(self).map_err(|e| Error::Config(format!("cannot write TOML: {e}")))
    }

    /// The settings as pretty-printed JSON, which [`from_json_str`](Self::from_json_str)
    /// reads back to an equal config.
    pub fn to_json_string(&self) -> Result<String> {
        serde_json::to_string_pretty(self)
            .map_err(|e| Error::Config(format!("cannot write JSON: {e}")))
    }

    /// Deserializes and validates, naming the key's full path in any error.
    fn from_deserializer<'de, D: Deserializer<'de>>(deserializer: D) -> Result<Self>
    where
        D::Error: std::fmt::Display,
    {
        let config: Self = serde_path_to_error::deserialize(deserializer).map_err(|e| {
            let path = e.path().to_string();
            let inner = e.into_inner().to_string();
            // toml prefixes its messages with a position that means nothing without the
            // document; the key path says where.
            let inner = inner.lines().last().unwrap_or_default().trim().to_string();
            if path == "." || path.is_empty() {
                Error::Config(inner)
            } else {
                Error::Config(format!("{path}: {inner}"))
            }
        })?;
        config.validate()?;
        Ok(config)
    }
}

/// `nms = "darknet"` (a method by its CLI name, [`NmsChoice::Named`]) or a table
/// `nms = { kind = "diou", beta = 0.6 }` ([`NmsChoice::Custom`], the postprocess crate's
/// `NmsMethod`).
impl Serialize for NmsChoice {
    fn serialize<S: Serializer>(&self, serializer: S) -> std::result::Result<S::Ok, S::Error> {
        match self {
            NmsChoice::Named(name) => name.serialize(serializer),
            NmsChoice::Custom(method) => method.serialize(serializer),
        }
    }
}

impl<'de> Deserialize<'de> for NmsChoice {
    fn deserialize<D: Deserializer<'de>>(deserializer: D) -> std::result::Result<Self, D::Error> {
        struct ChoiceVisitor;
        impl<'de> Visitor<'de> for ChoiceVisitor {
            type Value = NmsChoice;

            fn expecting(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
                f.write_str("an NMS method name or a table with `kind`")
            }

            fn visit_str<E: de::Error>(self, v: &str) -> std::result::Result<NmsChoice, E> {
                v.parse().map(NmsChoice::Named).map_err(E::custom)
            }

            fn visit_map<A: MapAccess<'de>>(
                self,
                map: A,
            ) -> std::result::Result<NmsChoice, A::Error> {
                Deserialize::deserialize(de::value::MapAccessDeserializer::new(map))
                    .map(NmsChoice::Custom)
            }
        }
        deserializer.deserialize_any(ChoiceVisitor)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use lifebuoy_postprocess::{NmsMethod, NmsMethodName};
    use lifebuoy_ranging::{KalmanConfig, TemporalConfig};

    fn example_file() -> std::path::PathBuf {
        Path::new(env!("CARGO_MANIFEST_DIR")).join("cfg/pipeline.toml")
    }

    fn error_of(toml: &str) -> String {
        match PipelineConfig::from_toml_str(toml) {
            Ok(config) => panic!("{toml:?} loaded: {config:?}"),
            Err(e) => e.to_string(),
        }
    }

    #[test]
    fn the_commented_example_file_is_the_default() {
        let config = PipelineConfig::from_file(example_file()).unwrap();
        assert_eq!(config, PipelineConfig::default());
    }

    #[test]
    fn configs_round_trip_through_toml_and_json() {
        let mut custom = PipelineConfig {
            nms: NmsChoice::Custom(NmsMethod::weighted_diou()),
            nms_threshold: 0.5,
            ..PipelineConfig::default()
        };
        custom.detect.thresh = 0.3;
        custom.temporal = TemporalConfig::Kalman(KalmanConfig::default());
        custom.ranging.camera.fov_deg = 90.0;
        for config in [PipelineConfig::default(), custom] {
            let toml = config.to_toml_string().unwrap();
            assert_eq!(
                PipelineConfig::from_toml_str(&toml).unwrap(),
                config,
                "{toml}"
            );
            let json = config.to_json_string().unwrap();
            assert_eq!(
                PipelineConfig::from_json_str(&json).unwrap(),
                config,
                "{json}"
            );
        }
        // A partial document fills in the defaults.
        let partial =
            PipelineConfig::from_toml_str("nms = \"greedy\"\n[speed]\nfull_speed_mps = 4.0\n")
                .unwrap();
        assert_eq!(partial.nms, NmsChoice::Named(NmsMethodName::Greedy));
        assert_eq!(partial.speed.full_speed_mps, 4.0);
        assert_eq!(partial.ranging, PipelineConfig::default().ranging);
    }

    #[test]
    fn unknown_keys_are_errors_naming_them() {
        let e = error_of("nms_treshold = 0.5\n");
        assert!(e.contains("nms_treshold"), "{e}");
        let e = error_of("[ranging.camera]\nfov_dg = 90.0\n");
        assert!(e.contains("ranging.camera") && e.contains("fov_dg"), "{e}");
        let e = error_of("[temporal]\nkind = \"kalman\"\ngate = 3.0\n");
        assert!(e.contains("temporal") && e.contains("gate"), "{e}");
        let e = error_of("[detect]\nthreshold = 0.3\n");
        assert!(e.contains("detect") && e.contains("threshold"), "{e}");
        let e = error_of("nms = { kind = \"diou\", betta = 0.6 }\n");
        assert!(e.contains("nms") && e.contains("betta"), "{e}");
    }

    #[test]
    fn out_of_range_values_are_errors_naming_the_key() {
        for (toml, key) in [
            ("[ranging.camera]\nfov_deg = 200.0\n", "fov_deg"),
            ("nms_threshold = 1.5\n", "nms_threshold"),
            ("[detect]\nthresh = 1.0\n", "detect.thresh"),
            ("[speed]\ncoast_speed_mps = -1.0\n", "coast_speed_mps"),
            ("[ranging.real_sizes]\nhand = -20.0\n", "hand"),
            ("[temporal]\nkind = \"blend\"\nlambda = 1.5\n", "lambda"),
            ("nms = \"fastest\"\n", "nms"),
            ("[detect]\nresize = \"crop\"\n", "detect.resize"),
        ] {
            let e = error_of(toml);
            assert!(e.contains(key), "{toml:?}: {e}");
        }
        let e = PipelineConfig::from_json_str("{\"speed\": {\"full_above_m\": 2.0}}")
            .unwrap_err()
            .to_string();
        assert!(e.contains("speed"), "{e}");
    }

    #[test]
    fn files_are_read_by_extension() {
        let dir = std::env::temp_dir().join(format!("lifebuoy-config-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let json = dir.join("pipeline.json");
        std::fs::write(&json, PipelineConfig::default().to_json_string().unwrap()).unwrap();
        assert_eq!(
            PipelineConfig::from_file(&json).unwrap(),
            PipelineConfig::default()
        );
        let yaml = dir.join("pipeline.yaml");
        std::fs::write(&yaml, "nms: greedy\n").unwrap();
        let e = PipelineConfig::from_file(&yaml).unwrap_err().to_string();
        assert!(
            e.contains("pipeline.yaml") && e.contains(".toml or .json"),
            "{e}"
        );
        let bad = dir.join("bad.toml");
        std::fs::write(&bad, "[speed]\nful_speed_mps = 4.0\n").unwrap();
        let e = PipelineConfig::from_file(&bad).unwrap_err().to_string();
        assert!(e.contains("bad.toml") && e.contains("ful_speed_mps"), "{e}");
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
