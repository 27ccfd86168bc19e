//! The shared machinery of the `serde` feature: every configuration struct deserializes
//! through a private mirror of its fields and then its own `validate`, so that a value out
//! of range is an error naming its key instead of a configuration that fails later.

use crate::error::RangingError;

/// The deserialization error for a configuration that failed its `validate`.
///
/// [`RangingError::InvalidParameter`] and [`RangingError::InvalidRealSize`] already name the
/// key (or the class) in their message; the other variants a `validate` returns are prefixed
/// with the key they are about, e.g. `fov_deg: field of view 200 deg is outside (0, 180)`.
/// `resolution_keys` are the keys of a resolution's width and height in the type being
/// deserialized (`["width_px", "height_px"]` for a camera).
pub(crate) fn invalid<E: serde::de::Error>(
    error: RangingError,
    resolution_keys: [&'static str; 2],
) -> E {
    let key = match &error {
        RangingError::InvalidFov { .. } => Some("fov_deg"),
        RangingError::InvalidResolution { width_px, .. } => {
            let [width, height] = resolution_keys;
            Some(if *width_px == 0 { width } else { height })
        }
        RangingError::InvalidCalibration { a, .. } => {
            Some(if a.is_finite() && *a > 0.0 { "b" } else { "a" })
        }
        RangingError::InvalidLambda { .. } => Some("lambda"),
        _ => None,
    };
    match key {
        Some(key) => E::custom(format_args!("{key}: {error}")),
        None => E::custom(error),
    }
}

/// Implements `Deserialize` for a configuration struct through a private mirror struct:
///
/// ```text
/// deserialize_validated!(Camera as "Camera" via CameraFields {
///     fov_deg: f64, width_px: u32, height_px: u32,
/// } resolution ["width_px", "height_px"]);
/// ```
///
/// The mirror has the same fields and keys, `#[serde(default, deny_unknown_fields)]`, and
/// takes its defaults from the type's `Default`; the fields are converted with `From` both
/// ways (the identity unless a field's mirror type differs). The result must pass the type's
/// `validate(&self) -> Result<()>`, whose error becomes [`invalid`]'s message. Every field
/// must be listed: the conversions destructure without `..`, so a new field is a compile
/// error here. The name after `as` is the one serde's messages use ("expected struct Camera").
macro_rules! deserialize_validated {
    (
        $ty:ident as $name:literal via $fields:ident { $($field:ident: $fty:ty),+ $(,)? }
        resolution $resolution:expr
    ) => {
        const _: () = {
            #[derive(serde::Deserialize)]
            #[serde(rename = $name, default, deny_unknown_fields)]
            struct $fields {
                $($field: $fty,)+
            }

            impl Default for $fields {
                fn default() -> Self {
                    let $ty { $($field,)+ } = <$ty as Default>::default();
                    Self { $($field: From::from($field),)+ }
                }
            }

            impl<'de> serde::Deserialize<'de> for $ty {
                fn deserialize<D: serde::Deserializer<'de>>(
                    deserializer: D,
                ) -> core::result::Result<Self, D::Error> {
                    let $fields { $($field,)+ } = $fields::deserialize(deserializer)?;
                    let value = $ty { $($field: From::from($field),)+ };
                    value
                        .validate()
                        .map_err(|e| $crate::serde_support::invalid(e, $resolution))?;
                    Ok(value)
                }
            }
        };
    };
    (
        $ty:ident as $name:literal via $fields:ident { $($field:ident: $fty:ty),+ $(,)? }
    ) => {
        $crate::serde_support::deserialize_validated!(
            $ty as $name via $fields { $($field: $fty),+ }
            resolution ["width_px", "height_px"]
        );
    };
}
pub(crate) use deserialize_validated;

/// Test helpers shared by the modules' serde tests.
#[cfg(test)]
pub(crate) mod test_util {
    use alloc::string::{String, ToString};

    /// TOML text of a value (panics if it cannot be serialized).
    pub(crate) fn to_toml<T: serde::Serialize>(value: &T) -> String {
        toml::to_string(value).unwrap()
    }

    /// The error message of parsing `text` as a `T`, which must fail.
    pub(crate) fn toml_error<T: serde::de::DeserializeOwned + core::fmt::Debug>(
        text: &str,
    ) -> String {
        match toml::from_str::<T>(text) {
            Ok(value) => panic!("{text:?} was accepted as {value:?}"),
            Err(e) => e.message().to_string(),
        }
    }

    /// The error message of parsing `text` as JSON, which must fail.
    pub(crate) fn json_error<T: serde::de::DeserializeOwned + core::fmt::Debug>(
        text: &str,
    ) -> String {
        match serde_json::from_str::<T>(text) {
            Ok(value) => panic!("{text:?} was accepted as {value:?}"),
            Err(e) => e.to_string(),
        }
    }

    /// Default → TOML → value and Default → JSON → value give the default back.
    pub(crate) fn assert_round_trips<T>(value: &T)
    where
        T: serde::Serialize + serde::de::DeserializeOwned + PartialEq + core::fmt::Debug,
    {
        let text = to_toml(value);
        assert_eq!(&toml::from_str::<T>(&text).unwrap(), value, "TOML:\n{text}");
        let json = serde_json::to_string(value).unwrap();
        assert_eq!(
            &serde_json::from_str::<T>(&json).unwrap(),
            value,
            "JSON: {json}"
        );
    }
}
