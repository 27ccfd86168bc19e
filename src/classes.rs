//! Class names of a detector (darknet `.names` files) and the paper's defaults.

use std::path::Path;

use lifebuoy_core::yolov4::LIFEBUOY_CLASSES;

use crate::error::{Error, Result};

/// The names of a detector's classes, indexed by class id.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ClassNames(Vec<String>);

impl ClassNames {
    /// The paper's six labels (§IV.B): face, face_side, arm, hand, back, lifejacket.
    pub fn lifebuoy() -> Self {
        Self(LIFEBUOY_CLASSES.iter().map(|s| s.to_string()).collect())
    }

    /// Names from a list.
    pub fn new(names: Vec<String>) -> Self {
        Self(names)
    }

    /// Parses a darknet `.names` file: one name per line, surrounding whitespace trimmed, blank
    /// trailing lines ignored.
    pub fn parse(text: &str) -> Self {
        let mut names: Vec<String> = text.lines().map(|l| l.trim().to_string()).collect();
        while names.last().is_some_and(|n| n.is_empty()) {
            names.pop();
        }
        Self(names)
    }

    /// Reads a `.names` file and checks it has `classes` entries.
    pub fn from_file(path: impl AsRef<Path>, classes: usize) -> Result<Self> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| Error::Io {
            path: path.into(),
            source,
        })?;
        let text = String::from_utf8(bytes).map_err(|_| Error::Names {
            path: path.into(),
            message: "not UTF-8 text".into(),
        })?;
        let names = Self::parse(&text);
        if names.len() != classes {
            return Err(Error::Names {
                path: path.into(),
                message: format!("{} names for a model with {classes} classes", names.len()),
            });
        }
        Ok(names)
    }

    /// Default names for a model with `classes` classes: the paper's labels for 6, else
    /// `class_0`, `class_1`, ...
    pub fn default_for(classes: usize) -> Self {
        if classes == LIFEBUOY_CLASSES.len() {
            Self::lifebuoy()
        } else {
            Self((0..classes).map(|i| format!("class_{i}")).collect())
        }
    }

    /// The name of class `id` (`class_<id>` beyond the list).
    pub fn name(&self, id: usize) -> String {
        self.0
            .get(id)
            .cloned()
            .unwrap_or_else(|| format!("class_{id}"))
    }

    /// Number of names.
    pub fn len(&self) -> usize {
        self.0.len()
    }

    /// Whether there are no names.
    pub fn is_empty(&self) -> bool {
        self.0.is_empty()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_names_files() {
        let n = ClassNames::parse("person\r\nbicycle \n\n");
        assert_eq!(n.len(), 2);
        assert_eq!(n.name(1), "bicycle");
        assert_eq!(n.name(7), "class_7");
        assert_eq!(ClassNames::default_for(6).name(3), "hand");
        assert_eq!(ClassNames::default_for(2).name(1), "class_1");
    }
}
