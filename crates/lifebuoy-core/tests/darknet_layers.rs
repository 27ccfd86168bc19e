//! Shape inference, parameter counts and BFLOPs against darknet's own layer tables
//! (`../shared/reference/darknet/<model>.layers.txt`) and weights file sizes.
#![allow(clippy::unwrap_used, clippy::expect_used)] // tests and benches may unwrap

use lifebuoy_test_support as support;

use lifebuoy_core::darknet::{LayerKind, NetworkSpec, weights::expected_len};
use support::{shared, shared_models};

/// (index, output (w, h, c) or flat count, bflops) from one line of darknet's table.
/// One row of darknet's layer table: the index, the output shape, the BFLOPs if any.
type LayerRow = (usize, Vec<usize>, Option<f64>);

fn parse_table(text: &str) -> (Vec<LayerRow>, f64) {
    let mut rows = Vec::new();
    let mut total = None;
    for line in text.lines() {
        if let Some(rest) = line.trim().strip_prefix("Total BFLOPS") {
            total = rest.trim().parse::<f64>().ok();
            continue;
        }
        let mut tokens = line.split_whitespace();
        let Some(index) = tokens.next().and_then(|t| t.parse::<usize>().ok()) else {
            continue;
        };
        let after = if let Some(p) = line.find("->") {
            &line[p + 2..]
        } else if let Some(p) = line.find("outputs:") {
            &line[p + 8..]
        } else {
            rows.push((index, vec![], None));
            continue;
        };
        let nums: Vec<&str> = after.split_whitespace().collect();
        let mut dims = Vec::new();
        let mut bf = None;
        let mut i = 0;
        while i < nums.len() {
            match nums[i] {
                "x" => {}
                "BF" => {}
                t if t.contains('.') => bf = t.parse::<f64>().ok(),
                t => {
                    if let Ok(v) = t.parse::<usize>() {
                        dims.push(v)
                    }
                }
            }
            i += 1;
        }
        rows.push((index, dims, bf));
    }
    (rows, total.expect("no Total BFLOPS line"))
}

#[test]
fn shapes_and_bflops_match_darknet_tables() {
    for (name, cfg, weights, _) in shared_models() {
        let text = std::fs::read_to_string(&cfg).unwrap();
        let spec = NetworkSpec::from_cfg(&text).unwrap_or_else(|e| panic!("{name}: {e}"));
        let table =
            std::fs::read_to_string(shared(&format!("reference/darknet/{name}.layers.txt")))
                .unwrap();
        let (rows, total) = parse_table(&table);
        assert_eq!(rows.len(), spec.layers.len(), "{name}: layer count");
        for (index, dims, bf) in rows {
            let layer = &spec.layers[index];
            let o = layer.output;
            match dims.len() {
                3 => assert_eq!(
                    (dims[0], dims[1], dims[2]),
                    (o.w, o.h, o.c),
                    "{name} layer {index} output"
                ),
                1 if matches!(layer.kind, LayerKind::AvgPool) => {
                    assert_eq!(dims[0], o.c, "{name} layer {index}")
                }
                1 | 2 => assert_eq!(
                    *dims.last().unwrap(),
                    o.len(),
                    "{name} layer {index} flat size"
                ),
                _ => assert!(
                    matches!(layer.kind, LayerKind::Yolo(_) | LayerKind::ScaleChannels(_)),
                    "{name} layer {index}: {dims:?}"
                ),
            }
            if let Some(bf) = bf {
                assert!(
                    (layer.bflops() - bf).abs() <= 0.0005 + 1e-9,
                    "{name} layer {index}: {} vs {bf}",
                    layer.bflops()
                );
            }
        }
        assert!(
            (spec.bflops() - total).abs() <= 0.002,
            "{name}: total {} vs {total}",
            spec.bflops()
        );
        // The weights file is exactly header + parameters (../shared/README.md).
        let len = std::fs::metadata(&weights).unwrap().len();
        assert_eq!(expected_len(&spec, 20), len, "{name}: weights size");
    }
}

#[test]
fn yolov4_family_cfgs_parse_with_the_documented_sizes() {
    let v4 =
        NetworkSpec::from_cfg(&std::fs::read_to_string(shared("cfg/yolov4.cfg")).unwrap()).unwrap();
    assert_eq!(v4.layers.len(), 162);
    assert_eq!(v4.yolo_layers(), vec![139, 150, 161]);
    // A full yolov4.weights is 257,717,640 bytes (issue 2).
    assert_eq!(expected_len(&v4, 20), 257_717_640);
    let tiny =
        NetworkSpec::from_cfg(&std::fs::read_to_string(shared("cfg/yolov4-tiny.cfg")).unwrap())
            .unwrap();
    assert_eq!(tiny.yolo_layers(), vec![30, 37]);
    assert!(v4.unused_options.is_empty(), "{:?}", v4.unused_options);
    assert!(tiny.unused_options.is_empty(), "{:?}", tiny.unused_options);
}
