//! Annotated images for the examples: boxes, labels with confidences, and the frame's bearing
//! and distance in a banner (like the paper's Fig. 9). Text is lifebuoy-eval's bitmap renderer
//! ([`lifebuoy_eval::text`], the public-domain 8x8 font), scaled to the image size.

use image::{Rgb, RgbImage};
use lifebuoy_postprocess::BBox;

use crate::pipeline::FrameReport;

/// A colour per class id (a fixed, distinguishable palette).
pub fn class_color(class_id: usize) -> Rgb<u8> {
    const PALETTE: [[u8; 3]; 10] = [
        [230, 25, 75],
        [60, 180, 75],
        [255, 225, 25],
        [0, 130, 200],
        [245, 130, 48],
        [145, 30, 180],
        [70, 240, 240],
        [240, 50, 230],
        [210, 245, 60],
        [250, 190, 212],
    ];
    Rgb(PALETTE[class_id % PALETTE.len()])
}

/// Draws an axis-aligned rectangle outline, clipped to the image.
pub fn draw_rect(image: &mut RgbImage, bbox: BBox, color: Rgb<u8>, thickness: u32) {
    let (w, h) = (image.width() as i64, image.height() as i64);
    if w == 0 || h == 0 || bbox.validate().is_err() {
        return;
    }
    let clamp = |v: f32, max: i64| (v.round() as i64).clamp(0, max - 1);
    let (x0, y0, x1, y1) = (
        clamp(bbox.xmin, w),
        clamp(bbox.ymin, h),
        clamp(bbox.xmax, w),
        clamp(bbox.ymax, h),
    );
    for t in 0..thickness as i64 {
        for x in x0..=x1 {
            for y in [y0 + t, y1 - t] {
                if (0..h).contains(&y) {
                    image.put_pixel(x as u32, y as u32, color);
                }
            }
        }
        for y in y0..=y1 {
            for x in [x0 + t, x1 - t] {
                if (0..w).contains(&x) {
                    image.put_pixel(x as u32, y as u32, color);
                }
            }
        }
    }
}

/// Draws `text` with its top-left corner at (x, y) on a filled background, each font pixel
/// `scale` image pixels wide; clipped to the image. Returns the text width in pixels.
pub fn draw_text(
    image: &mut RgbImage,
    x: i64,
    y: i64,
    text: &str,
    scale: u32,
    fg: Rgb<u8>,
    bg: Rgb<u8>,
) -> i64 {
    let width = lifebuoy_eval::text::text_width(text, i64::from(scale));
    let (iw, ih) = (i64::from(image.width()), i64::from(image.height()));
    lifebuoy_eval::text::rasterize(text, i64::from(scale), |dx, dy, on| {
        let (px, py) = (x + dx, y + dy);
        if (0..iw).contains(&px) && (0..ih).contains(&py) {
            image.put_pixel(px as u32, py as u32, if on { fg } else { bg });
        }
    });
    width
}

/// Draws a frame report onto a copy of the frame: one box per detection labelled
/// `name confidence`, coloured by person (`#id` for a tracked person) with the target's parts
/// drawn twice as thick and marked `*`; detections that are not body parts keep their class
/// colour. A banner gives the target's identification, bearing and distance.
pub fn annotate(frame: &RgbImage, report: &FrameReport) -> RgbImage {
    let mut out = frame.clone();
    let scale = (out.width().max(out.height()) / 500).max(1);
    let black = Rgb([0, 0, 0]);
    let mut person_of = vec![None; report.detections.len()];
    for (k, person) in report.persons.iter().enumerate() {
        for &i in &person.parts {
            if let Some(slot) = person_of.get_mut(i) {
                *slot = Some((k, person.id));
            }
        }
    }
    for (d, person) in report.detections.iter().zip(&person_of) {
        let (color, thickness, tag) = match *person {
            Some((k, id)) => {
                let is_target = id.is_some() && id == report.target;
                let tag = match id {
                    Some(id) => format!("#{id}{} ", if is_target { "*" } else { "" }),
                    None => String::new(),
                };
                let palette = id.map_or(k, |id| id as usize);
                (
                    class_color(palette),
                    (scale + 1) * if is_target { 2 } else { 1 },
                    tag,
                )
            }
            None => (class_color(d.class_id), scale + 1, String::new()),
        };
        draw_rect(&mut out, d.bbox, color, thickness);
        let label = format!("{tag}{} {:.2}", d.class_name, d.confidence);
        let y = (d.bbox.ymin as i64 - 8 * scale as i64).max(0);
        draw_text(
            &mut out,
            d.bbox.xmin.max(0.0) as i64,
            y,
            &label,
            scale,
            black,
            color,
        );
    }
    let banner = match (report.identified, report.bearing_deg, report.distance_m) {
        (true, Some(b), Some(d)) => format!(
            "PERSON IN WATER{}  sum {:.2}  bearing {:+.1}\u{b0}  distance {:.2} m  {}",
            report.target.map_or(String::new(), |id| format!(" #{id}")),
            report.confidence_sum,
            b,
            d,
            report.level_name()
        ),
        (true, _, _) => format!("PERSON IN WATER  sum {:.2}", report.confidence_sum),
        (false, _, _) => format!("no person  sum {:.2}", report.confidence_sum),
    };
    draw_text(&mut out, 0, 0, &banner, scale, Rgb([255, 255, 255]), black);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn persons_get_their_colour_and_the_target_a_thicker_box() {
        use crate::pipeline::{Detection, PersonReport};
        let detection = |class_id: usize, x: f32| Detection {
            class_id,
            class_name: "face".into(),
            confidence: 0.9,
            bbox: BBox::new(x, 40.0, x + 40.0, 90.0),
        };
        let person = |id, part| PersonReport {
            id: Some(id),
            identified: true,
            parts: vec![part],
            ..PersonReport::default()
        };
        let report = FrameReport {
            width: 200,
            height: 100,
            detections: vec![detection(0, 20.0), detection(0, 120.0)],
            identified: true,
            confidence_sum: 0.9,
            bearing_deg: Some(-20.0),
            distance_m: Some(5.0),
            distance_filtered_m: Some(5.0),
            command: lifebuoy_ranging::SpeedCommand {
                level: lifebuoy_ranging::SpeedLevel::Cruise,
                speed_mps: 2.0,
                heading_deg: Some(-20.0),
            },
            persons: vec![person(3, 0), person(4, 1)],
            target: Some(3),
            measurement: Default::default(),
        };
        let out = annotate(&RgbImage::new(200, 100), &report);
        // Scale 1: boxes are 2 px thick, the target's 4 px; colours by track ID.
        assert_eq!(out.get_pixel(20, 70), &class_color(3));
        assert_eq!(out.get_pixel(23, 70), &class_color(3), "target: 4 px");
        assert_eq!(out.get_pixel(120, 70), &class_color(4));
        assert_eq!(out.get_pixel(123, 70), &Rgb([0, 0, 0]), "other: 2 px");
        assert_ne!(class_color(3), class_color(4));
    }

    #[test]
    fn rectangle_and_text_are_drawn_and_clipped() {
        let mut img = RgbImage::new(40, 30);
        draw_rect(
            &mut img,
            BBox::new(5.0, 5.0, 20.0, 15.0),
            Rgb([255, 0, 0]),
            1,
        );
        assert_eq!(img.get_pixel(5, 10), &Rgb([255, 0, 0]));
        assert_eq!(img.get_pixel(20, 5), &Rgb([255, 0, 0]));
        assert_eq!(img.get_pixel(10, 10), &Rgb([0, 0, 0]));
        // Boxes partly or wholly outside, or with NaN, do not panic.
        draw_rect(
            &mut img,
            BBox::new(-50.0, -50.0, 500.0, 500.0),
            Rgb([0, 255, 0]),
            2,
        );
        draw_rect(
            &mut img,
            BBox::new(f32::NAN, 0.0, 1.0, 1.0),
            Rgb([0, 255, 0]),
            2,
        );
        let w = draw_text(
            &mut img,
            35,
            25,
            "Ab\u{b0}",
            1,
            Rgb([1, 2, 3]),
            Rgb([9, 9, 9]),
        );
        assert_eq!(w, 24);
        // 'A' row 0 of font8x8 is 0x0C: columns 2 and 3 lit.
        let mut img = RgbImage::new(8, 8);
        draw_text(&mut img, 0, 0, "A", 1, Rgb([255, 255, 255]), Rgb([0, 0, 0]));
        assert_eq!(img.get_pixel(2, 0), &Rgb([255, 255, 255]));
        assert_eq!(img.get_pixel(0, 0), &Rgb([0, 0, 0]));
    }
}
