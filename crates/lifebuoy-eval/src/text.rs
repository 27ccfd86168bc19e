//! Bitmap text in the public-domain `font8x8` font: the project's one text renderer, used by
//! the plots of this crate and by the `lifebuoy` crate's annotated images. Nothing is read
//! from the system (no font files).

use font8x8::{BASIC_FONTS, LATIN_FONTS, UnicodeFonts};

/// Width in pixels of `text` at `scale` pixels per font pixel.
pub fn text_width(text: &str, scale: i64) -> i64 {
    text.chars().count() as i64 * 8 * scale.max(1)
}

/// The 8x8 glyph of `ch`: Basic Latin, else Latin-1, else `?`.
fn glyph(ch: char) -> [u8; 8] {
    BASIC_FONTS
        .get(ch)
        .or_else(|| LATIN_FONTS.get(ch))
        .or_else(|| BASIC_FONTS.get('?'))
        .unwrap_or([0; 8])
}

/// Rasterises `text` left to right, each font pixel `scale` pixels wide: calls
/// `pixel(dx, dy, on)` for every pixel of the text's `text_width x 8 * scale` box, `(dx, dy)`
/// from its top-left corner, `on` where the glyph is set. Callers place (and, for vertical
/// text, turn) the pixels.
pub fn rasterize(text: &str, scale: i64, mut pixel: impl FnMut(i64, i64, bool)) {
    let s = scale.max(1);
    for (k, ch) in text.chars().enumerate() {
        for (gy, bits) in glyph(ch).iter().enumerate() {
            for gx in 0..8 {
                let on = bits >> gx & 1 == 1;
                let (u, v) = ((k as i64 * 8 + gx) * s, gy as i64 * s);
                for dy in 0..s {
                    for dx in 0..s {
                        pixel(u + dx, v + dy, on);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn glyphs_are_font8x8s_at_scale() {
        // 'A' row 0 of font8x8 is 0x0C: columns 2 and 3 lit.
        let mut lit = Vec::new();
        let mut count = 0;
        rasterize("A", 2, |x, y, on| {
            count += 1;
            if on && y < 2 {
                lit.push((x, y));
            }
        });
        assert_eq!(count, 16 * 16);
        lit.sort_by_key(|&(x, y)| (y, x));
        assert_eq!(
            lit,
            [
                (4, 0),
                (5, 0),
                (6, 0),
                (7, 0),
                (4, 1),
                (5, 1),
                (6, 1),
                (7, 1)
            ]
        );
        assert_eq!(text_width("abc", 3), 72);
        // An unknown character is drawn as `?`, a Latin-1 one as itself.
        let set = |s: &str| {
            let mut v = Vec::new();
            rasterize(s, 1, |x, y, on| v.push((x, y, on)));
            v
        };
        assert_eq!(set("\u{2603}"), set("?"));
        assert_ne!(set("é"), set("?"));
    }
}
