//! The real sizes W of the body-part classes (Table I), keyed by class name.
//!
//! The table is also the definition of *which classes are body parts*: a detection whose
//! class is in the table counts towards the identification sum (Eq. 4) and is ranged
//! (Eq. 5-10); any other detection is ignored by the ranging.

use alloc::string::String;
use alloc::vec::Vec;

use crate::error::{RangingError, Result};

/// The paper's Table I: real size W in centimetres per class. W is "the maximum diagonal
/// distance of length and width of object" (§V.C), to match the box diagonal of Eq. 8.
/// The paper prints the second class as `face(side)`; it is keyed `face_side` here.
pub const TABLE_I_CM: [(&str, f64); 6] = [
    ("face", 30.0),
    ("face_side", 30.0),
    ("arm", 50.0),
    ("hand", 20.0),
    ("back", 70.0),
    ("lifejacket", 70.0),
];

/// Real size W (cm) assumed for a whole `person` box, for COCO/VOC demo models.
///
/// **An assumption, not from the paper**: the diagonal of a standing adult's box, about
/// 170 cm tall and 50 cm wide, is about 177 cm; rounded to 180 cm. A person in the water
/// shows much less than that (head and shoulders), so a `person` box of a swimmer will range
/// too far; the paper's part classes avoid this. Use it for demos, recalibrate for real use.
pub const PERSON_REAL_SIZE_CM: f64 = 180.0;

/// One entry of a [`RealSizeTable`].
///
/// With the `serde` feature it serializes as `{ class_name, real_size_cm }` (a table is
/// serialized as a map instead, see [`RealSizeTable`]); there is no `Deserialize`, since an
/// entry alone is not checked: load a [`RealSizeTable`].
#[derive(Debug, Clone, PartialEq)]
#[cfg_attr(feature = "serde", derive(serde::Serialize))]
pub struct RealSize {
    /// The detector's class name.
    pub class_name: String,
    /// Real size W in centimetres (finite, positive).
    pub real_size_cm: f64,
}

/// Real sizes W per class name (Table I), extendable. Entries are always valid: names are
/// non-empty and unique, sizes finite and positive (checked on insertion).
///
/// # Serde
/// With the `serde` feature, a map from class name to real size W in centimetres, serialized
/// in the table's order; deserializing inserts the entries in the order the format hands
/// them over, each through [`insert`](Self::insert), so an empty name or a size that is not
/// finite and positive is an error naming the class, and so is a class listed twice (JSON
/// allows that; TOML does not). A loaded table **replaces** Table I as a whole (list every
/// body-part class; an empty map means that nothing is a body part). In a
/// [`RangingConfig`](crate::RangingConfig):
/// ```toml
/// [real_sizes]
/// face = 30.0
/// face_side = 30.0
/// hand = 20.0
/// person = 180.0
/// ```
/// The order only matters for [`iter`](Self::iter) (and `==`); note that the `toml` crate
/// hands a table's keys over sorted unless its `preserve_order` feature is on.
#[derive(Debug, Clone, PartialEq)]
pub struct RealSizeTable {
    entries: Vec<RealSize>,
}

impl Default for RealSizeTable {
    /// The paper's Table I ([`TABLE_I_CM`]).
    fn default() -> Self {
        let entries = TABLE_I_CM
            .iter()
            .map(|&(name, cm)| RealSize {
                class_name: String::from(name),
                real_size_cm: cm,
            })
            .collect();
        Self { entries }
    }
}

impl RealSizeTable {
    /// A table with no class: nothing is a body part.
    pub fn empty() -> Self {
        Self {
            entries: Vec::new(),
        }
    }

    /// Table I plus `person` at [`PERSON_REAL_SIZE_CM`] (an assumption, see there).
    pub fn with_person() -> Self {
        let mut table = Self::default();
        table.entries.push(RealSize {
            class_name: String::from("person"),
            real_size_cm: PERSON_REAL_SIZE_CM,
        });
        table
    }

    /// Adds a class, or replaces the real size of a class already in the table.
    pub fn insert(&mut self, class_name: &str, real_size_cm: f64) -> Result<()> {
        if class_name.is_empty() {
            return Err(RangingError::EmptyClassName);
        }
        if !(real_size_cm.is_finite() && real_size_cm > 0.0) {
            return Err(RangingError::InvalidRealSize {
                class: String::from(class_name),
                real_size_cm,
            });
        }
        match self.entries.iter_mut().find(|e| e.class_name == class_name) {
            Some(entry) => entry.real_size_cm = real_size_cm,
            None => self.entries.push(RealSize {
                class_name: String::from(class_name),
                real_size_cm,
            }),
        }
        Ok(())
    }

    /// [`insert`](Self::insert) as a builder step.
    pub fn with(mut self, class_name: &str, real_size_cm: f64) -> Result<Self> {
        self.insert(class_name, real_size_cm)?;
        Ok(self)
    }

    /// Removes a class (it stops being a body part); returns its real size if it was there.
    pub fn remove(&mut self, class_name: &str) -> Option<f64> {
        let index = self
            .entries
            .iter()
            .position(|e| e.class_name == class_name)?;
        Some(self.entries.remove(index).real_size_cm)
    }

    /// Real size W in cm of a class, or `None` if the class is not a body part.
    pub fn get(&self, class_name: &str) -> Option<f64> {
        self.entries
            .iter()
            .find(|e| e.class_name == class_name)
            .map(|e| e.real_size_cm)
    }

    /// The entries, in insertion order.
    pub fn iter(&self) -> impl Iterator<Item = &RealSize> {
        self.entries.iter()
    }

    /// Number of classes.
    pub fn len(&self) -> usize {
        self.entries.len()
    }

    /// Whether no class is a body part.
    pub fn is_empty(&self) -> bool {
        self.entries.is_empty()
    }
}

#[cfg(feature = "serde")]
impl serde::Serialize for RealSizeTable {
    fn serialize<S: serde::Serializer>(
        &self,
        serializer: S,
    ) -> core::result::Result<S::Ok, S::Error> {
        use serde::ser::SerializeMap;
        let mut map = serializer.serialize_map(Some(self.len()))?;
        for entry in self.iter() {
            map.serialize_entry(&entry.class_name, &entry.real_size_cm)?;
        }
        map.end()
    }
}

#[cfg(feature = "serde")]
impl<'de> serde::Deserialize<'de> for RealSizeTable {
    fn deserialize<D: serde::Deserializer<'de>>(
        deserializer: D,
    ) -> core::result::Result<Self, D::Error> {
        struct TableVisitor;

        impl<'de> serde::de::Visitor<'de> for TableVisitor {
            type Value = RealSizeTable;

            fn expecting(&self, f: &mut core::fmt::Formatter<'_>) -> core::fmt::Result {
                f.write_str("a map from class name to real size in cm")
            }

            fn visit_map<A: serde::de::MapAccess<'de>>(
                self,
                mut map: A,
            ) -> core::result::Result<RealSizeTable, A::Error> {
                use serde::de::Error;
                let mut table = RealSizeTable::empty();
                while let Some((class_name, real_size_cm)) = map.next_entry::<String, f64>()? {
                    if table.get(&class_name).is_some() {
                        return Err(A::Error::custom(format_args!(
                            "class `{class_name}` is listed twice in the real-size table"
                        )));
                    }
                    table
                        .insert(&class_name, real_size_cm)
                        .map_err(A::Error::custom)?;
                }
                Ok(table)
            }
        }

        deserializer.deserialize_map(TableVisitor)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn default_is_table_i() {
        let t = RealSizeTable::default();
        assert_eq!(t.len(), 6);
        assert_eq!(t.get("face"), Some(30.0));
        assert_eq!(t.get("face_side"), Some(30.0));
        assert_eq!(t.get("arm"), Some(50.0));
        assert_eq!(t.get("hand"), Some(20.0));
        assert_eq!(t.get("back"), Some(70.0));
        assert_eq!(t.get("lifejacket"), Some(70.0));
        assert_eq!(t.get("person"), None);
        assert_eq!(t.get("boat"), None);
    }

    #[test]
    fn extend_replace_remove() {
        let mut t = RealSizeTable::with_person();
        assert_eq!(t.get("person"), Some(PERSON_REAL_SIZE_CM));
        assert_eq!(t.insert("hand", 22.0), Ok(()));
        assert_eq!(t.get("hand"), Some(22.0));
        assert_eq!(t.len(), 7);
        assert_eq!(t.remove("person"), Some(PERSON_REAL_SIZE_CM));
        assert_eq!(t.remove("person"), None);
        let t = RealSizeTable::empty().with("head", 25.0);
        assert_eq!(t.map(|t| t.get("head")), Ok(Some(25.0)));
    }

    #[test]
    fn bad_entries_are_rejected() {
        let mut t = RealSizeTable::empty();
        assert_eq!(t.insert("", 10.0), Err(RangingError::EmptyClassName));
        for cm in [0.0, -5.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                t.insert("x", cm),
                Err(RangingError::InvalidRealSize { .. })
            ));
        }
        assert!(t.is_empty());
    }

    #[cfg(feature = "serde")]
    mod with_serde {
        use super::*;
        use crate::serde_support::test_util::*;

        #[test]
        fn table_i_round_trips_in_order() {
            assert_round_trips(&RealSizeTable::default());
            assert_round_trips(&RealSizeTable::with_person());
            assert_round_trips(&RealSizeTable::empty());
            assert_eq!(
                serde_json::to_string(&RealSizeTable::default()).unwrap(),
                r#"{"face":30.0,"face_side":30.0,"arm":50.0,"hand":20.0,"back":70.0,"lifejacket":70.0}"#
            );
        }

        #[test]
        fn file_order_is_kept() {
            let t: RealSizeTable = toml::from_str("hand = 22.0\nface = 31").unwrap();
            let names: Vec<&str> = t.iter().map(|e| e.class_name.as_str()).collect();
            assert_eq!(names, ["hand", "face"]);
            assert_eq!(
                (t.get("hand"), t.get("face"), t.len()),
                (Some(22.0), Some(31.0), 2)
            );
        }

        #[test]
        fn bad_entries_are_named() {
            let e = toml_error::<RealSizeTable>("face = 30.0\nhand = -20.0");
            assert_eq!(
                e,
                "real size of `hand` is -20 cm; it must be finite and positive"
            );
            let e = toml_error::<RealSizeTable>("arm = 0");
            assert!(e.contains("`arm`"), "{e}");
            let e = toml_error::<RealSizeTable>("back = inf");
            assert!(e.contains("`back`"), "{e}");
            let e = toml_error::<RealSizeTable>("\"\" = 10.0");
            assert_eq!(e, "a class name in the real-size table is empty");
            let e = json_error::<RealSizeTable>(r#"{"face": 30.0, "face": 25.0}"#);
            assert!(e.contains("class `face` is listed twice"), "{e}");
            let e = json_error::<RealSizeTable>(r#"{"face": "30 cm"}"#);
            assert!(e.contains("invalid type"), "{e}");
            let e = json_error::<RealSizeTable>(r#"[["face", 30.0]]"#);
            assert!(
                e.contains("a map from class name to real size in cm"),
                "{e}"
            );
        }
    }
}
