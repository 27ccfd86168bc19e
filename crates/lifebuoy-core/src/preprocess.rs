//! Image → network input, with darknet's own arithmetic (`src/image.c`): pixels scaled by
//! `1/255` into planar RGB, bilinear `resize_image` with aligned corners (horizontal pass then
//! vertical pass, in `f32`), and `letterbox_image` (aspect-preserving resize, 0.5 grey border).
//!
//! Using another resize (half-pixel centres, as OpenCV and most libraries do) moves darknet
//! models' confidences by up to 0.12, so the exact transcription matters.

use std::io::{BufRead, BufReader, Cursor, Seek};
use std::path::Path;

use image::{DynamicImage, ImageDecoder, ImageError, ImageReader};
use rayon::prelude::*;

use crate::error::{Error, InputError};

/// Caps on the images [`decode_image`] accepts. The width and height are checked against the
/// file's header before any pixel is decoded; `max_alloc` bounds the decoder's memory (the
/// image crate's [`image::Limits::max_alloc`], which counts the decoded pixel buffer).
///
/// The defaults, 16384 x 16384 pixels and 512 MiB, admit any camera frame; a 16384 x 16384 RGB
/// image needs 768 MiB and is refused by `max_alloc`, so the largest 8-bit RGB image that
/// decodes is about 179 million pixels. [`PlanarImage::from_image`] then needs 12 more bytes per
/// pixel (three `f32` planes, plus an RGB copy for non-RGB images): size the limits to the
/// device's memory.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct ImageLimits {
    /// Largest accepted width in pixels (default 16384).
    pub max_width: u32,
    /// Largest accepted height in pixels (default 16384).
    pub max_height: u32,
    /// Largest memory, in bytes, the decoder may allocate, output buffer included (default
    /// 512 MiB).
    pub max_alloc: u64,
}

impl Default for ImageLimits {
    fn default() -> Self {
        Self {
            max_width: 16384,
            max_height: 16384,
            max_alloc: 512 * 1024 * 1024,
        }
    }
}

impl ImageLimits {
    fn to_image_limits(self) -> image::Limits {
        let mut limits = image::Limits::default();
        limits.max_image_width = Some(self.max_width);
        limits.max_image_height = Some(self.max_height);
        limits.max_alloc = Some(self.max_alloc);
        limits
    }
}

/// The file extensions of the formats [`decode_image`] accepts (PNG and JPEG), lower-case:
/// what a folder of frames or a data set may hold. Other formats are reported as
/// [`InputError::UnknownFormat`] rather than listed and then failing.
pub const IMAGE_EXTENSIONS: &[&str] = &["png", "jpg", "jpeg"];

/// Decodes a PNG or JPEG image from memory under `limits` (format guessed from the content).
///
/// Every bit depth and colour type the `image` crate decodes is returned as it is (grey, grey +
/// alpha, RGB, RGBA, 8 or 16 bits, palette PNGs expanded); [`PlanarImage::from_image`] turns any
/// of them into RGB.
///
/// # Errors
/// [`InputError::UnknownFormat`] for bytes that are neither PNG nor JPEG (GIF, BMP, ... are
/// not decoded),
/// [`InputError::EmptyImage`] for a header announcing zero width or height,
/// [`InputError::ImageTooLarge`] beyond `max_width` x `max_height` (checked before decoding),
/// [`InputError::DecodeLimit`] when decoding would exceed `max_alloc`, and
/// [`InputError::Decode`] for a corrupt or truncated file.
pub fn decode_image(bytes: &[u8], limits: &ImageLimits) -> Result<DynamicImage, InputError> {
    decode_image_from(Cursor::new(bytes), limits)
}

/// [`decode_image`] on a file, read through a buffer (never more than the decoder asks for).
///
/// # Errors
/// [`Error::Io`] when the file cannot be opened or read, [`Error::Input`] (naming the file)
/// with the errors of [`decode_image`].
#[allow(clippy::result_large_err)] // the crate's `Error`, as `DarknetNetwork::from_files`
pub fn decode_image_file(
    path: impl AsRef<Path>,
    limits: &ImageLimits,
) -> Result<DynamicImage, Error> {
    let path = path.as_ref();
    let file = std::fs::File::open(path).map_err(|source| Error::Io {
        path: path.into(),
        source,
    })?;
    decode_image_from(BufReader::new(file), limits).map_err(|source| Error::Input {
        path: Some(path.into()),
        source,
    })
}

/// [`decode_image`] from any seekable buffered reader.
///
/// # Errors
/// As [`decode_image`]; an I/O error while reading is [`InputError::Decode`].
pub fn decode_image_from<R: BufRead + Seek>(
    reader: R,
    limits: &ImageLimits,
) -> Result<DynamicImage, InputError> {
    let mut reader = ImageReader::new(reader)
        .with_guessed_format()
        .map_err(|e| InputError::Decode(e.to_string()))?;
    // Only the decoders this build has (the `image` crate guesses more formats than that).
    if !matches!(
        reader.format(),
        Some(image::ImageFormat::Png | image::ImageFormat::Jpeg)
    ) {
        return Err(InputError::UnknownFormat);
    }
    // Width and height are checked here, from the header, to report them; the image crate gets
    // only the memory limit (its own size check would fail without saying the size).
    let mut decoder_limits = limits.to_image_limits();
    decoder_limits.max_image_width = None;
    decoder_limits.max_image_height = None;
    reader.limits(decoder_limits);
    let decoder = reader.into_decoder().map_err(|e| decode_error(e, limits))?;
    let (width, height) = decoder.dimensions();
    if width == 0 || height == 0 {
        return Err(InputError::EmptyImage { width, height });
    }
    if width > limits.max_width || height > limits.max_height {
        return Err(InputError::ImageTooLarge {
            width,
            height,
            max_width: limits.max_width,
            max_height: limits.max_height,
        });
    }
    let needed = decoder.total_bytes();
    if needed > limits.max_alloc {
        return Err(InputError::DecodeLimit {
            max_alloc: limits.max_alloc,
            message: format!("the {width}x{height} pixels take {needed} bytes"),
        });
    }
    DynamicImage::from_decoder(decoder).map_err(|e| decode_error(e, limits))
}

fn decode_error(error: ImageError, limits: &ImageLimits) -> InputError {
    match error {
        ImageError::Limits(e) => InputError::DecodeLimit {
            max_alloc: limits.max_alloc,
            message: e.to_string(),
        },
        ImageError::Unsupported(e) => InputError::Decode(format!("unsupported: {e}")),
        other => InputError::Decode(other.to_string()),
    }
}

/// How an image is fitted to the network input. In a config file: `"from-cfg"`, `"stretch"` or
/// `"letterbox"`.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "kebab-case")]
pub enum ResizeMode {
    /// What the cfg says: letterbox if `[net] letter_box=1`, else stretch.
    #[default]
    FromCfg,
    /// Stretch to the network size, ignoring the aspect ratio (darknet's `resize_image`).
    Stretch,
    /// Keep the aspect ratio and pad with 0.5 grey (darknet's `letterbox_image`).
    Letterbox,
}

/// A planar (CHW) float image, values in `[0, 1]`, as darknet's `image` struct.
#[derive(Debug, Clone, PartialEq)]
pub struct PlanarImage {
    /// Width in pixels.
    pub width: usize,
    /// Height in pixels.
    pub height: usize,
    /// Channels (3 for RGB).
    pub channels: usize,
    /// `channels * height * width` values, channel-major.
    pub data: Vec<f32>,
}

impl PlanarImage {
    /// Converts any `image` image to 3-channel RGB planes scaled by `1/255`, as darknet's
    /// `load_image_stb` with 3 channels: grey is replicated, alpha dropped, 16-bit images are
    /// reduced to 8 bits by the `image` crate (stb shifts right by 8; values may differ by one
    /// grey level).
    pub fn from_image(image: &DynamicImage) -> Result<Self, InputError> {
        let (width, height) = (image.width(), image.height());
        if width == 0 || height == 0 {
            return Err(InputError::EmptyImage { width, height });
        }
        let rgb = match image {
            DynamicImage::ImageRgb8(rgb) => std::borrow::Cow::Borrowed(rgb),
            other => std::borrow::Cow::Owned(other.to_rgb8()),
        };
        let (w, h) = (width as usize, height as usize);
        // darknet: (float)data[src] / 255. — a double division rounded to float, per value.
        let level: [f32; 256] = std::array::from_fn(|v| (v as f64 / 255.0) as f32);
        let mut data = vec![0f32; 3 * w * h];
        let plane = w * h;
        let (r, rest) = data.split_at_mut(plane);
        let (g, b) = rest.split_at_mut(plane);
        // Rows in parallel: one pass reads each RGB row and writes the three planes' rows.
        r.par_chunks_mut(w)
            .zip(g.par_chunks_mut(w))
            .zip(b.par_chunks_mut(w))
            .zip(rgb.as_raw().par_chunks(3 * w))
            .for_each(|(((r, g), b), src)| {
                for (((r, g), b), px) in r.iter_mut().zip(g).zip(b).zip(src.chunks_exact(3)) {
                    *r = level[usize::from(px[0])];
                    *g = level[usize::from(px[1])];
                    *b = level[usize::from(px[2])];
                }
            });
        Ok(Self {
            width: w,
            height: h,
            channels: 3,
            data,
        })
    }

    /// A `fill`-valued image.
    pub fn filled(width: usize, height: usize, channels: usize, fill: f32) -> Self {
        Self {
            width,
            height,
            channels,
            data: vec![fill; width * height * channels],
        }
    }

    #[cfg(test)]
    fn at(&self, x: usize, y: usize, c: usize) -> f32 {
        self.data[c * self.width * self.height + y * self.width + x]
    }

    /// darknet's `resize_image`: bilinear with `scale = (in - 1) / (out - 1)`, a horizontal
    /// pass into an intermediate image then a vertical pass, all in `f32`. The last column and
    /// row copy the source's last column and row; a 1-pixel source is replicated.
    pub fn resize(&self, w: usize, h: usize) -> Self {
        if w == self.width && h == self.height {
            return self.clone();
        }
        let (iw, ih, c) = (self.width, self.height, self.channels);
        let w_scale = (iw as f32 - 1.0) / (w as f32 - 1.0);
        let h_scale = (ih as f32 - 1.0) / (h as f32 - 1.0);
        // Each output column's source column and weight, computed once for all rows. The last
        // column (and every column of a 1-pixel-wide source) copies the source's last column.
        let columns: Vec<Option<(usize, f32)>> = (0..w)
            .map(|col| {
                (col != w - 1 && iw != 1).then(|| {
                    let sx = col as f32 * w_scale;
                    // `min` never binds for sane sizes (sx < iw - 1); it keeps `ix + 1` in the
                    // image whatever rounding does.
                    let ix = (sx as usize).min(iw - 2);
                    (ix, sx - ix as f32)
                })
            })
            .collect();
        // Horizontal pass: part is w x ih per channel, one source row per task.
        let mut part = vec![0f32; w * ih * c];
        part.par_chunks_mut(w.max(1))
            .zip(self.data.par_chunks(iw.max(1)))
            .for_each(|(dst, src)| {
                for (d, tap) in dst.iter_mut().zip(&columns) {
                    *d = match *tap {
                        Some((ix, dx)) => (1.0 - dx) * src[ix] + dx * src[ix + 1],
                        None => src[iw - 1],
                    };
                }
            });
        // Vertical pass, one output row per task.
        let mut out = vec![0f32; w * h * c];
        out.par_chunks_mut(w.max(1))
            .enumerate()
            .for_each(|(i, row)| {
                let (k, r) = (i / h, i % h);
                // A 1-row output takes the last row, as a 1-column output takes the last column
                // (darknet computes 0 * inf = NaN here and returns a NaN image).
                let (iy, dy) = if h == 1 {
                    (ih - 1, 0.0)
                } else {
                    let sy = r as f32 * h_scale;
                    let iy = (sy as usize).min(ih - 1);
                    (iy, sy - iy as f32)
                };
                let src = &part[k * w * ih + iy * w..k * w * ih + (iy + 1) * w];
                for (o, s) in row.iter_mut().zip(src) {
                    *o = (1.0 - dy) * s;
                }
                if r == h - 1 || ih == 1 || iy + 1 >= ih {
                    return;
                }
                let next = &part[k * w * ih + (iy + 1) * w..k * w * ih + (iy + 2) * w];
                for (o, s) in row.iter_mut().zip(next) {
                    *o += dy * s;
                }
            });
        Self {
            width: w,
            height: h,
            channels: c,
            data: out,
        }
    }

    /// darknet's `letterbox_image`: resize to fit inside `w x h` keeping the aspect ratio
    /// (integer arithmetic as darknet), centre it on a 0.5 grey canvas.
    pub fn letterbox(&self, w: usize, h: usize) -> Self {
        let (new_w, new_h) = letterbox_size(self.width, self.height, w, h);
        let resized = self.resize(new_w, new_h);
        let mut boxed = Self::filled(w, h, self.channels, 0.5);
        let (dx, dy) = ((w - new_w) / 2, (h - new_h) / 2); // letterbox_size fits inside
        for k in 0..self.channels {
            for y in 0..new_h {
                let src = &resized.data
                    [k * new_w * new_h + y * new_w..k * new_w * new_h + (y + 1) * new_w];
                let start = k * w * h + (y + dy) * w + dx;
                boxed.data[start..start + new_w].copy_from_slice(src);
            }
        }
        boxed
    }
}

/// The size darknet's letterbox resizes to (`letterbox_image`, `correct_yolo_boxes`).
///
/// Always within `net_w x net_h` (darknet's `max(1)` is bounded by the network side, which only
/// matters for a zero-sized network), and `(net_w, net_h)` for a zero-sized image.
pub fn letterbox_size(
    image_w: usize,
    image_h: usize,
    net_w: usize,
    net_h: usize,
) -> (usize, usize) {
    if image_w == 0 || image_h == 0 {
        return (net_w, net_h);
    }
    if (net_w as f32 / image_w as f32) < (net_h as f32 / image_h as f32) {
        (net_w, ((image_h * net_w) / image_w).max(1).min(net_h))
    } else {
        (((image_w * net_h) / image_h).max(1).min(net_w), net_h)
    }
}

/// How boxes decoded in network coordinates map back to the original image.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ImageMapping {
    /// Original image width.
    pub image_width: usize,
    /// Original image height.
    pub image_height: usize,
    /// Network input width.
    pub net_width: usize,
    /// Network input height.
    pub net_height: usize,
    /// Whether the image was letterboxed.
    pub letterbox: bool,
}

impl ImageMapping {
    /// darknet's `correct_yolo_boxes` for one box: network-relative centre/size → image-relative.
    pub fn to_image(&self, b: crate::decode::RelativeBox) -> crate::decode::RelativeBox {
        let (netw, neth) = (self.net_width as i64, self.net_height as i64);
        let (new_w, new_h) = if self.letterbox {
            let (nw, nh) = letterbox_size(
                self.image_width,
                self.image_height,
                self.net_width,
                self.net_height,
            );
            (nw as i64, nh as i64)
        } else {
            (netw, neth)
        };
        let deltaw = (netw - new_w) as f32;
        let deltah = (neth - new_h) as f32;
        let ratiow = new_w as f32 / netw as f32;
        let ratioh = new_h as f32 / neth as f32;
        crate::decode::RelativeBox {
            x: ((f64::from(b.x) - f64::from(deltaw) / 2.0 / netw as f64) / f64::from(ratiow))
                as f32,
            y: ((f64::from(b.y) - f64::from(deltah) / 2.0 / neth as f64) / f64::from(ratioh))
                as f32,
            w: b.w * (1.0 / ratiow),
            h: b.h * (1.0 / ratioh),
        }
    }
}

/// Fits `image` to a `net_w x net_h` network input with `letterbox` or stretch.
pub fn fit_to_network(
    image: &PlanarImage,
    net_w: usize,
    net_h: usize,
    letterbox: bool,
) -> (PlanarImage, ImageMapping) {
    let fitted = if letterbox {
        image.letterbox(net_w, net_h)
    } else {
        image.resize(net_w, net_h)
    };
    let mapping = ImageMapping {
        image_width: image.width,
        image_height: image.height,
        net_width: net_w,
        net_height: net_h,
        letterbox,
    };
    (fitted, mapping)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn ramp(w: usize, h: usize) -> PlanarImage {
        let data = (0..3 * w * h).map(|i| (i % 97) as f32 / 97.0).collect();
        PlanarImage {
            width: w,
            height: h,
            channels: 3,
            data,
        }
    }

    /// darknet's `resize_image` (src/image.c) transcribed loop for loop, pixel by pixel.
    fn darknet_resize(im: &PlanarImage, w: usize, h: usize) -> Vec<f32> {
        let (iw, ih, c) = (im.width, im.height, im.channels);
        let w_scale = (iw as f32 - 1.0) / (w as f32 - 1.0);
        let h_scale = (ih as f32 - 1.0) / (h as f32 - 1.0);
        let mut part = vec![0f32; w * ih * c];
        for k in 0..c {
            for r in 0..ih {
                for col in 0..w {
                    part[k * w * ih + r * w + col] = if col == w - 1 || iw == 1 {
                        im.at(iw - 1, r, k)
                    } else {
                        let sx = col as f32 * w_scale;
                        let ix = sx as usize;
                        let dx = sx - ix as f32;
                        (1.0 - dx) * im.at(ix, r, k) + dx * im.at(ix + 1, r, k)
                    };
                }
            }
        }
        let mut out = vec![0f32; w * h * c];
        for k in 0..c {
            for r in 0..h {
                let sy = r as f32 * h_scale;
                let iy = sy as usize;
                let dy = sy - iy as f32;
                for col in 0..w {
                    out[k * w * h + r * w + col] = (1.0 - dy) * part[k * w * ih + iy * w + col];
                }
                if r == h - 1 || ih == 1 {
                    continue;
                }
                for col in 0..w {
                    out[k * w * h + r * w + col] += dy * part[k * w * ih + (iy + 1) * w + col];
                }
            }
        }
        out
    }

    #[test]
    fn resize_equals_darknets_loop_bit_for_bit() {
        for (iw, ih, w, h) in [
            (640, 424, 320, 320),
            (17, 9, 608, 416),
            (1, 5, 7, 3),
            (300, 1, 416, 2),
        ] {
            let img = ramp(iw, ih);
            let ours = img.resize(w, h).data;
            let theirs = darknet_resize(&img, w, h);
            assert!(
                ours.iter()
                    .zip(&theirs)
                    .all(|(a, b)| a.to_bits() == b.to_bits()),
                "{iw}x{ih} -> {w}x{h}"
            );
        }
    }

    #[test]
    fn from_image_scales_like_darknet() {
        let rgb =
            image::RgbImage::from_fn(5, 3, |x, y| image::Rgb([x as u8 * 50, y as u8 * 100, 255]));
        let planar = PlanarImage::from_image(&DynamicImage::ImageRgb8(rgb.clone()))
            .unwrap_or_else(|e| panic!("{e}"));
        for (x, y, px) in rgb.enumerate_pixels() {
            for k in 0..3 {
                let expected = (f64::from(px.0[k]) / 255.0) as f32;
                assert_eq!(
                    planar.at(x as usize, y as usize, k).to_bits(),
                    expected.to_bits()
                );
            }
        }
    }

    #[test]
    fn resize_keeps_corners_and_interpolates_linearly() {
        let img = PlanarImage {
            width: 3,
            height: 2,
            channels: 1,
            data: vec![0., 1., 2., 10., 11., 12.],
        };
        let r = img.resize(5, 3);
        // Aligned corners: corners copied exactly.
        assert_eq!(r.at(0, 0, 0), 0.0);
        assert_eq!(r.at(4, 0, 0), 2.0);
        assert_eq!(r.at(0, 2, 0), 10.0);
        assert_eq!(r.at(4, 2, 0), 12.0);
        // Centre: x scale 0.5, y scale 0.5 → halfway everywhere.
        assert!((r.at(1, 0, 0) - 0.5).abs() < 1e-6);
        assert!((r.at(2, 1, 0) - 6.0).abs() < 1e-6);
    }

    #[test]
    fn resize_to_same_size_is_identity_and_one_pixel_replicates() {
        let img = ramp(7, 5);
        assert_eq!(img.resize(7, 5), img);
        let one = PlanarImage {
            width: 1,
            height: 1,
            channels: 1,
            data: vec![0.25],
        };
        assert!(one.resize(4, 3).data.iter().all(|&v| v == 0.25));
    }

    #[test]
    fn letterbox_pads_with_grey_and_maps_boxes_back() {
        let img = ramp(200, 100);
        let boxed = img.letterbox(64, 64);
        assert_eq!((boxed.width, boxed.height), (64, 64));
        // 200x100 into 64x64: 64x32, offset 16 rows.
        assert_eq!(boxed.at(10, 0, 0), 0.5);
        assert_eq!(boxed.at(10, 63, 2), 0.5);
        assert_ne!(boxed.at(10, 16, 0), 0.5);
        let m = ImageMapping {
            image_width: 200,
            image_height: 100,
            net_width: 64,
            net_height: 64,
            letterbox: true,
        };
        // A box covering the whole content area maps to the whole image.
        let b = m.to_image(crate::decode::RelativeBox {
            x: 0.5,
            y: 0.5,
            w: 1.0,
            h: 0.5,
        });
        assert!((b.x - 0.5).abs() < 1e-6 && (b.y - 0.5).abs() < 1e-6);
        assert!((b.w - 1.0).abs() < 1e-6 && (b.h - 1.0).abs() < 1e-6);
    }

    #[test]
    fn one_row_outputs_and_zero_sized_networks_are_finite() {
        // darknet's formula computes 0 * inf = NaN for a 1-row output (0 / 0 for a 1-row
        // source): the row is the source's last row, as a 1-column output is its last column.
        let row = PlanarImage {
            width: 5,
            height: 1,
            channels: 1,
            data: vec![0.0, 0.25, 0.5, 0.75, 1.0],
        };
        assert_eq!(row.resize(3, 1).data, vec![0.0, 0.5, 1.0]);
        let img = ramp(7, 5);
        let r = img.resize(4, 1);
        assert_eq!(r.at(0, 0, 1), img.at(0, 4, 1));
        assert_eq!(r.at(3, 0, 2), img.at(6, 4, 2));
        assert!(r.data.iter().all(|v| v.is_finite()));
        // A 1000 x 1 frame letterboxed into 416 x 416 is resized to 416 x 1.
        assert_eq!(letterbox_size(1000, 1, 416, 416), (416, 1));
        let boxed = ramp(1000, 1).letterbox(416, 416);
        assert!(boxed.data.iter().all(|v| v.is_finite()));
        // A zero-sized network: darknet's max(1) made the content wider than the canvas.
        assert_eq!(letterbox_size(5, 5, 0, 0), (0, 0));
        assert!(img.letterbox(0, 0).data.is_empty());
    }

    #[test]
    fn empty_image_is_an_error() {
        let img = DynamicImage::new_rgb8(0, 0);
        assert_eq!(
            PlanarImage::from_image(&img),
            Err(InputError::EmptyImage {
                width: 0,
                height: 0
            })
        );
    }

    #[test]
    fn decode_image_reads_png_and_jpeg_and_names_other_bytes() {
        let image = DynamicImage::ImageLuma16(image::ImageBuffer::from_pixel(
            3,
            2,
            image::Luma([0x3333u16]),
        ));
        for format in [image::ImageFormat::Png, image::ImageFormat::Jpeg] {
            let mut bytes = Vec::new();
            let encoded = match format {
                image::ImageFormat::Jpeg => DynamicImage::ImageLuma8(image.to_luma8()),
                _ => image.clone(),
            };
            encoded
                .write_to(&mut Cursor::new(&mut bytes), format)
                .unwrap();
            let decoded = decode_image(&bytes, &ImageLimits::default()).unwrap();
            assert_eq!((decoded.width(), decoded.height()), (3, 2));
            let limits = ImageLimits {
                max_height: 1,
                ..ImageLimits::default()
            };
            assert_eq!(
                decode_image(&bytes, &limits),
                Err(InputError::ImageTooLarge {
                    width: 3,
                    height: 2,
                    max_width: 16384,
                    max_height: 1
                })
            );
        }
        assert_eq!(
            decode_image(b"BM not a png", &ImageLimits::default()),
            Err(InputError::UnknownFormat)
        );
    }

    #[test]
    fn grey_and_rgba_become_rgb() {
        let grey = DynamicImage::ImageLuma8(image::GrayImage::from_pixel(2, 2, image::Luma([51])));
        let p = PlanarImage::from_image(&grey).unwrap();
        assert_eq!(p.channels, 3);
        assert!(p.data.iter().all(|&v| v == 0.2));
        let rgba = DynamicImage::ImageRgba8(image::RgbaImage::from_pixel(
            1,
            1,
            image::Rgba([255, 0, 51, 7]),
        ));
        assert_eq!(
            PlanarImage::from_image(&rgba).unwrap().data,
            vec![1.0, 0.0, 0.2]
        );
    }
}
