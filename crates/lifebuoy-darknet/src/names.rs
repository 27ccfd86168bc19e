//! Darknet `.names` files: one class name per line, indexed by class id (darknet's
//! `get_labels`, `src/data.c`, which reads every line as it is; blank trailing lines, which
//! editors add, are dropped here, and surrounding whitespace is trimmed).

use std::path::Path;

use crate::error::NamesError;

/// The names of a detector's classes, indexed by class id.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct ClassNames {
    names: Vec<String>,
}

impl ClassNames {
    /// Names from a list.
    pub fn new(names: Vec<String>) -> Self {
        Self { names }
    }

    /// Parses a `.names` text: one name per line, surrounding whitespace trimmed, blank
    /// trailing lines ignored.
    pub fn parse(text: &str) -> Self {
        let mut names: Vec<String> = text.lines().map(|l| l.trim().to_string()).collect();
        while names.last().is_some_and(|n| n.is_empty()) {
            names.pop();
        }
        Self { names }
    }

    /// Reads a `.names` file.
    pub fn from_file(path: impl AsRef<Path>) -> Result<Self, NamesError> {
        let path = path.as_ref();
        let bytes = std::fs::read(path).map_err(|source| NamesError::Io {
            path: path.into(),
            source,
        })?;
        let text =
            String::from_utf8(bytes).map_err(|_| NamesError::NotText { path: path.into() })?;
        Ok(Self::parse(&text))
    }

    /// Reads a `.names` file and checks that it names `classes` classes.
    pub fn from_file_for(path: impl AsRef<Path>, classes: usize) -> Result<Self, NamesError> {
        let path = path.as_ref();
        let names = Self::from_file(path)?;
        if names.len() != classes {
            return Err(NamesError::Count {
                path: path.into(),
                found: names.len(),
                classes,
            });
        }
        Ok(names)
    }

    /// `class_0`, `class_1`, ... for a model with `classes` classes and no names file.
    pub fn numbered(classes: usize) -> Self {
        Self::new((0..classes).map(|i| format!("class_{i}")).collect())
    }

    /// The number of classes.
    pub fn len(&self) -> usize {
        self.names.len()
    }

    /// Whether there are no classes.
    pub fn is_empty(&self) -> bool {
        self.names.is_empty()
    }

    /// The name of `class_id`, if in range.
    pub fn get(&self, class_id: usize) -> Option<&str> {
        self.names.get(class_id).map(String::as_str)
    }

    /// The name of `class_id`, or `class_<id>` beyond the list (for display).
    pub fn name(&self, class_id: usize) -> String {
        self.get(class_id)
            .map_or_else(|| format!("class_{class_id}"), str::to_string)
    }

    /// The id of `name` (exact match after trimming; the first one if repeated).
    pub fn id_of(&self, name: &str) -> Option<usize> {
        let name = name.trim();
        self.names.iter().position(|n| n == name)
    }

    /// All names.
    pub fn names(&self) -> &[String] {
        &self.names
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn names_parse_like_darknet_without_trailing_blanks() {
        let names = ClassNames::parse(" person \r\nbicycle\n\ncar\n\n\n");
        assert_eq!(names.names(), ["person", "bicycle", "", "car"]);
        assert_eq!(names.get(3), Some("car"));
        assert_eq!(names.get(4), None);
        assert_eq!(names.name(4), "class_4");
        assert_eq!(names.id_of(" car"), Some(3));
        assert_eq!(names.id_of("truck"), None);
        assert!(ClassNames::parse("\n\n").is_empty());
        assert_eq!(ClassNames::numbered(2).names(), ["class_0", "class_1"]);
    }

    #[test]
    fn files_are_read_and_counted() {
        let dir = std::env::temp_dir().join(format!("lifebuoy-names-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
        let path = dir.join("two.names");
        std::fs::write(&path, "a\nb\n").unwrap_or_else(|e| panic!("{e}"));
        assert_eq!(
            ClassNames::from_file_for(&path, 2).map(|n| n.len()).ok(),
            Some(2)
        );
        let err = ClassNames::from_file_for(&path, 3)
            .err()
            .map(|e| e.to_string());
        assert_eq!(
            err,
            Some(format!(
                "{}: 2 names for a model with 3 classes",
                path.display()
            ))
        );
        std::fs::write(&path, [0xff, 0xfe]).unwrap_or_else(|e| panic!("{e}"));
        assert!(matches!(
            ClassNames::from_file(&path),
            Err(NamesError::NotText { .. })
        ));
        assert!(matches!(
            ClassNames::from_file(dir.join("missing.names")),
            Err(NamesError::Io { .. })
        ));
        std::fs::remove_dir_all(&dir).unwrap_or_else(|e| panic!("{e}"));
    }
}
