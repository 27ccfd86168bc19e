//! The crate must not pull `std` when built with `--no-default-features`. The build itself
//! (`cargo build -p lifebuoy-postprocess --no-default-features`, run by CI) proves the crate's
//! own code needs no `std` (it is `#![no_std]` and only names `std` under the `std` feature);
//! this test guards the other half: that no dependency can bring `std` back in.
#![allow(clippy::expect_used, clippy::unwrap_used)]

fn section<'a>(manifest: &'a str, header: &str) -> Vec<&'a str> {
    manifest
        .lines()
        .skip_while(|l| l.trim() != header)
        .skip(1)
        .take_while(|l| !l.trim_start().starts_with('['))
        .map(str::trim)
        .filter(|l| !l.is_empty() && !l.starts_with('#'))
        .collect()
}

#[test]
fn dependencies_are_no_std() {
    let manifest = include_str!("../Cargo.toml");
    for dep in section(manifest, "[dependencies]") {
        let name = dep.split('=').next().unwrap().trim();
        match name {
            // libm has no std feature at all.
            "libm" => {}
            // Everything else must opt out of its default (std) features.
            _ => assert!(
                dep.contains("default-features = false"),
                "dependency `{name}` keeps its default features: {dep}"
            ),
        }
    }
    let features = section(manifest, "[features]");
    assert!(features.contains(&r#"default = ["std"]"#), "{features:?}");
    assert!(
        features.contains(&r#"std = ["thiserror/std"]"#),
        "{features:?}"
    );
    // serde (default-features = false above) must not switch std on either.
    assert!(
        features.contains(&r#"serde = ["dep:serde"]"#),
        "{features:?}"
    );
}

#[test]
fn crate_root_is_no_std() {
    let lib = include_str!("../src/lib.rs");
    assert!(lib.contains("\n#![no_std]\n"));
    assert!(lib.contains("#[cfg(feature = \"std\")]\nextern crate std;"));
    // No module names std directly.
    for (name, src) in [
        ("bbox.rs", include_str!("../src/bbox.rs")),
        ("candidate.rs", include_str!("../src/candidate.rs")),
        ("config.rs", include_str!("../src/config.rs")),
        ("error.rs", include_str!("../src/error.rs")),
        ("nms/mod.rs", include_str!("../src/nms/mod.rs")),
        ("nms/grid.rs", include_str!("../src/nms/grid.rs")),
        ("nms/order.rs", include_str!("../src/nms/order.rs")),
        ("nms/greedy.rs", include_str!("../src/nms/greedy.rs")),
        ("nms/diou.rs", include_str!("../src/nms/diou.rs")),
        ("nms/soft.rs", include_str!("../src/nms/soft.rs")),
        ("nms/weighted.rs", include_str!("../src/nms/weighted.rs")),
    ] {
        assert!(
            !src.contains("use std::") && !src.contains(" std::"),
            "{name} names std"
        );
    }
}
