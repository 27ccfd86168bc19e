//! Class names of a detector: darknet `.names` files ([`ClassNames`], lifebuoy-darknet's one
//! parser) and the names a model gets without one.

use lifebuoy_core::yolov4::LIFEBUOY_CLASSES;
pub use lifebuoy_darknet::ClassNames;

/// The paper's six labels (§IV.B): face, face_side, arm, hand, back, lifejacket.
pub fn lifebuoy_class_names() -> ClassNames {
    ClassNames::new(LIFEBUOY_CLASSES.iter().map(|s| s.to_string()).collect())
}

/// Names for a model with `classes` classes and no `.names` file: the paper's labels for 6,
/// else `class_0`, `class_1`, ...
pub fn default_class_names(classes: usize) -> ClassNames {
    if classes == LIFEBUOY_CLASSES.len() {
        lifebuoy_class_names()
    } else {
        ClassNames::numbered(classes)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_the_papers_labels_for_six_classes() {
        assert_eq!(default_class_names(6).name(3), "hand");
        assert_eq!(default_class_names(2).name(1), "class_1");
        assert_eq!(default_class_names(2).name(7), "class_7");
    }
}
