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
#[derive(Debug, Clone, PartialEq)]
pub struct RealSize {
    /// The detector's class name.
    pub class_name: String,
    /// Real size W in centimetres (finite, positive).
    pub real_size_cm: f64,
}

/// Real sizes W per class name (Table I), extendable. Entries are always valid: names are
/// non-empty and unique, sizes finite and positive (checked on insertion).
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
}
