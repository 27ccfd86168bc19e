//! Data sets on disk: images paired with their label files by file stem.

use std::path::{Path, PathBuf};

use crate::error::{EvalError, Result};
use crate::labels::LabelFormat;

/// Image file extensions [`pair_by_stem`] picks up (case-insensitive): exactly the formats
/// lifebuoy's decoder accepts (`lifebuoy_core::IMAGE_EXTENSIONS`, checked by a test of the
/// `lifebuoy` crate), so a listed image never fails for its format.
pub const IMAGE_EXTENSIONS: &[&str] = &["png", "jpg", "jpeg"];

/// An image and its label file.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DatasetItem {
    /// The image.
    pub image: PathBuf,
    /// `<labels dir>/<image stem>.<txt|xml>`, or `None` when there is none.
    pub label: Option<PathBuf>,
}

/// Images paired with label files by stem.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct Pairing {
    /// Every image of the images directory, sorted by path.
    pub items: Vec<DatasetItem>,
    /// Label files whose stem matches no image, sorted.
    pub orphan_labels: Vec<PathBuf>,
}

impl Pairing {
    /// Images without a label file.
    pub fn unlabeled(&self) -> impl Iterator<Item = &Path> {
        self.items
            .iter()
            .filter(|i| i.label.is_none())
            .map(|i| i.image.as_path())
    }
}

fn list_dir(dir: &Path) -> Result<Vec<PathBuf>> {
    let io = |source| EvalError::Io {
        path: dir.into(),
        source,
    };
    let mut out = Vec::new();
    for entry in std::fs::read_dir(dir).map_err(io)? {
        let path = entry.map_err(io)?.path();
        if path.is_file() {
            out.push(path);
        }
    }
    out.sort();
    Ok(out)
}

fn has_extension(path: &Path, exts: &[&str]) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| exts.iter().any(|x| x.eq_ignore_ascii_case(e)))
}

/// Pairs every image of `images_dir` ([`IMAGE_EXTENSIONS`]) with `<stem>.txt` (YOLO) or
/// `<stem>.xml` (VOC) in `labels_dir` (which may be the same directory). Not recursive. Two
/// images of one stem (`a.jpg`, `a.png`) share the label file `a.txt`.
pub fn pair_by_stem(images_dir: &Path, labels_dir: &Path, format: LabelFormat) -> Result<Pairing> {
    let ext = format.extension();
    let images: Vec<PathBuf> = list_dir(images_dir)?
        .into_iter()
        .filter(|p| has_extension(p, IMAGE_EXTENSIONS))
        .collect();
    let labels: Vec<PathBuf> = list_dir(labels_dir)?
        .into_iter()
        .filter(|p| has_extension(p, &[ext]))
        .collect();
    let stem = |p: &Path| p.file_stem().map(|s| s.to_os_string());
    let by_stem: std::collections::BTreeMap<_, PathBuf> = labels
        .iter()
        .filter_map(|l| stem(l).map(|s| (s, l.clone())))
        .collect();
    let image_stems: std::collections::BTreeSet<_> =
        images.iter().filter_map(|i| stem(i)).collect();
    let items: Vec<DatasetItem> = images
        .iter()
        .map(|image| DatasetItem {
            image: image.clone(),
            label: stem(image).and_then(|s| by_stem.get(&s).cloned()),
        })
        .collect();
    let orphan_labels = labels
        .into_iter()
        .filter(|l| stem(l).is_none_or(|s| !image_stems.contains(&s)))
        .collect();
    Ok(Pairing {
        items,
        orphan_labels,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::error::LabelErrorKind;
    use crate::labels::fixtures::classes;
    use crate::labels::{LabelConfig, load_labels};

    #[test]
    fn pairing_and_missing_labels() {
        let dir = std::env::temp_dir().join(format!("lifebuoy-eval-pair-{}", std::process::id()));
        let (images, labels) = (dir.join("images"), dir.join("labels"));
        std::fs::create_dir_all(&images).unwrap();
        std::fs::create_dir_all(&labels).unwrap();
        for f in ["a.jpg", "b.PNG", "c.png", "notes.md"] {
            std::fs::write(images.join(f), b"").unwrap();
        }
        std::fs::write(labels.join("a.txt"), "0 0.5 0.5 0.5 0.5\n").unwrap();
        std::fs::write(labels.join("b.txt"), "").unwrap();
        std::fs::write(labels.join("z.txt"), "").unwrap();
        std::fs::write(labels.join("c.xml"), "").unwrap();
        let pairing = pair_by_stem(&images, &labels, LabelFormat::Yolo).unwrap();
        let stems: Vec<_> = pairing
            .items
            .iter()
            .map(|i| (i.image.file_name().unwrap().to_owned(), i.label.is_some()))
            .collect();
        assert_eq!(
            stems,
            [
                ("a.jpg".into(), true),
                ("b.PNG".into(), true),
                ("c.png".into(), false)
            ]
        );
        assert_eq!(pairing.orphan_labels, [labels.join("z.txt")]);
        assert_eq!(pairing.unlabeled().count(), 1);
        let c = classes();
        let opts = LabelConfig::default();
        let l = load_labels(&pairing.items[0], LabelFormat::Yolo, (10, 10), &c, &opts).unwrap();
        assert_eq!(l.objects.len(), 1);
        let l = load_labels(&pairing.items[1], LabelFormat::Yolo, (10, 10), &c, &opts).unwrap();
        assert!(l.objects.is_empty() && l.warnings.is_empty());
        let l = load_labels(&pairing.items[2], LabelFormat::Yolo, (10, 10), &c, &opts).unwrap();
        assert!(l.objects.is_empty());
        assert_eq!(l.warnings.len(), 1);
        let voc = pair_by_stem(&images, &labels, LabelFormat::Voc).unwrap();
        assert_eq!(voc.items[2].label, Some(labels.join("c.xml")));
        let e = load_labels(&voc.items[2], LabelFormat::Voc, (10, 10), &c, &opts).unwrap_err();
        assert!(matches!(e.label_kind(), Some(LabelErrorKind::Malformed(_))));
        assert!(matches!(
            pair_by_stem(&dir.join("nope"), &labels, LabelFormat::Yolo),
            Err(EvalError::Io { .. })
        ));
        assert!("VOC".parse::<LabelFormat>().is_ok() && "coco".parse::<LabelFormat>().is_err());
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
