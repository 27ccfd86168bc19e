//! Frame sources for the rescue loop: a folder of images, a video file, camera or stream decoded
//! by an `ffmpeg` child process, or raw frames on any reader (standard input).
//!
//! A source yields one item per frame: a decoded [`Frame`] with its timestamp, or a
//! [`FrameFault`] saying why that frame is unusable (a truncated JPEG, a zero-byte file, a raw
//! stream cut inside a frame). A fault is not the end: the loop reports it and goes on. When
//! [`FrameSource::next_frame`] returns `None` the source has ended, and
//! [`FrameSource::finish`] tells a clean end (the last file, the end of a video or of standard
//! input) from a failure (ffmpeg exiting with an error, a read error), with the reason.
//!
//! Timestamps: a folder's come from its frame rate (`index / fps`); a video's are the stream's
//! own presentation times (ffmpeg's `showinfo` `pts_time`, with `-fps_mode passthrough`, so
//! a variable-rate stream keeps its timing); raw frames on a reader and live ffmpeg inputs
//! (cameras, URLs) are stamped at arrival.
//!
//! ffmpeg is run as a plain child process (`std::process`) writing `rgb24` frames to a pipe,
//! not through a wrapper crate: the protocol is two pipes and one line format, it adds no
//! dependency to the library, and the reader below checks every byte count itself.

use std::collections::VecDeque;
use std::io::{BufRead, BufReader, ErrorKind, Read};
use std::path::{Path, PathBuf};
use std::process::{Child, ChildStdout, Command, Stdio};
use std::sync::mpsc;
use std::time::Instant;

use image::{DynamicImage, RgbImage};
use lifebuoy_core::{IMAGE_EXTENSIONS, ImageLimits, decode_image_file};

/// One decoded frame.
#[derive(Debug, Clone)]
pub struct Frame {
    /// Index in the source, from 0 (faults count too).
    pub index: u64,
    /// Timestamp, seconds (see the [module documentation](self)).
    pub t_s: f64,
    /// Where it came from: the file name, or the stream's label.
    pub label: String,
    /// When the source handed it over (the start of its latency).
    pub arrived: Instant,
    /// The pixels.
    pub image: DynamicImage,
}

/// A frame that could not be used; the loop reports it and goes on.
#[derive(Debug, Clone, PartialEq)]
pub struct FrameFault {
    /// Index in the source, from 0.
    pub index: u64,
    /// Timestamp, seconds, as the frame would have had.
    pub t_s: f64,
    /// The file name or stream label.
    pub label: String,
    /// What is wrong with it.
    pub message: String,
}

/// Why a source could not be opened or ended abnormally.
#[derive(Debug, thiserror::Error)]
pub enum SourceError {
    /// A file, folder or pipe could not be read.
    #[error("{what}: {source}")]
    Io {
        /// The path or stream.
        what: String,
        /// The error.
        #[source]
        source: std::io::Error,
    },
    /// The `ffmpeg` program is missing, or it failed.
    #[error("ffmpeg: {0}")]
    Ffmpeg(String),
    /// An impossible source description (no frames in a folder, a zero frame size, a bad
    /// frame rate).
    #[error("{0}")]
    Invalid(String),
}

/// A stream of frames (see the [module documentation](self)).
pub trait FrameSource: Send {
    /// The next frame, or the fault of the next frame; `None` once the source has ended.
    fn next_frame(&mut self) -> Option<Result<Frame, FrameFault>>;

    /// After `None`: `Ok` for a clean end, else why the source failed.
    fn finish(&mut self) -> Result<(), SourceError>;

    /// Whether frames arrive in real time (a camera, a URL, standard input), so that a slow
    /// detector must drop frames rather than fall behind.
    fn is_live(&self) -> bool;
}

/// Whether `path` has one of the [`IMAGE_EXTENSIONS`] (any case): a file a folder source reads.
pub fn is_image_file(path: &Path) -> bool {
    path.extension()
        .and_then(|e| e.to_str())
        .is_some_and(|e| IMAGE_EXTENSIONS.contains(&e.to_ascii_lowercase().as_str()))
}

/// The frames of a folder, in file-name order, at `fps` frames per second.
#[derive(Debug)]
pub struct FolderSource {
    frames: Vec<PathBuf>,
    fps: f64,
    limits: ImageLimits,
    next: usize,
}

impl FolderSource {
    /// Lists the images (the extensions of [`IMAGE_EXTENSIONS`], any case) of `dir`.
    ///
    /// # Errors
    /// The folder cannot be read, holds no image, or `fps` is not positive.
    pub fn open(dir: &Path, fps: f64, limits: ImageLimits) -> Result<Self, SourceError> {
        check_fps(fps)?;
        let io = |source| SourceError::Io {
            what: dir.display().to_string(),
            source,
        };
        let mut frames = Vec::new();
        for entry in std::fs::read_dir(dir).map_err(io)? {
            let path = entry.map_err(io)?.path();
            if is_image_file(&path) {
                frames.push(path);
            }
        }
        frames.sort();
        if frames.is_empty() {
            return Err(SourceError::Invalid(format!(
                "{}: no {} frames",
                dir.display(),
                IMAGE_EXTENSIONS.join("/")
            )));
        }
        Ok(Self {
            frames,
            fps,
            limits,
            next: 0,
        })
    }

    /// The frame files, in order.
    pub fn files(&self) -> &[PathBuf] {
        &self.frames
    }
}

impl FrameSource for FolderSource {
    fn next_frame(&mut self) -> Option<Result<Frame, FrameFault>> {
        let path = self.frames.get(self.next)?;
        let index = self.next as u64;
        self.next += 1;
        let t_s = index as f64 / self.fps;
        let label = path
            .file_name()
            .map_or_else(String::new, |n| n.to_string_lossy().into_owned());
        // A file's frame "arrives" when it is opened: decoding is part of its latency.
        let arrived = Instant::now();
        Some(match decode_image_file(path, &self.limits) {
            Ok(image) => Ok(Frame {
                index,
                t_s,
                label,
                arrived,
                image,
            }),
            Err(e) => Err(FrameFault {
                index,
                t_s,
                label,
                message: one_line(&e.to_string()),
            }),
        })
    }

    fn finish(&mut self) -> Result<(), SourceError> {
        Ok(())
    }

    fn is_live(&self) -> bool {
        false
    }
}

/// The pixel layout of raw frames.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RawFormat {
    /// 3 bytes per pixel, R G B, rows top to bottom.
    Rgb24,
    /// Planar Y, then U and V at half resolution in both directions (rounded up), BT.601
    /// limited range (what `libcamera-vid --codec yuv420` and ffmpeg's `yuv420p` write).
    Yuv420p,
}

impl RawFormat {
    /// Bytes of one `width x height` frame, `None` on overflow.
    pub fn frame_bytes(self, width: u32, height: u32) -> Option<usize> {
        let (w, h) = (width as usize, height as usize);
        match self {
            Self::Rgb24 => w.checked_mul(h)?.checked_mul(3),
            Self::Yuv420p => {
                let chroma = w.div_ceil(2).checked_mul(h.div_ceil(2))?;
                w.checked_mul(h)?.checked_add(chroma.checked_mul(2)?)
            }
        }
    }

    /// Converts one frame of exactly [`RawFormat::frame_bytes`] bytes.
    fn to_image(self, width: u32, height: u32, bytes: Vec<u8>) -> Option<DynamicImage> {
        match self {
            Self::Rgb24 => RgbImage::from_raw(width, height, bytes).map(DynamicImage::ImageRgb8),
            Self::Yuv420p => Some(DynamicImage::ImageRgb8(yuv420p_to_rgb(
                width, height, &bytes,
            )?)),
        }
    }
}

impl std::str::FromStr for RawFormat {
    type Err = String;
    fn from_str(s: &str) -> Result<Self, String> {
        match s {
            "rgb24" => Ok(Self::Rgb24),
            "yuv420p" => Ok(Self::Yuv420p),
            other => Err(format!("unknown raw format `{other}` (rgb24 or yuv420p)")),
        }
    }
}

/// BT.601 limited-range YUV 4:2:0 to RGB, the conversion ffmpeg's swscale applies by default
/// for `yuv420p -> rgb24`, each channel rounded and clamped to 0-255.
fn yuv420p_to_rgb(width: u32, height: u32, bytes: &[u8]) -> Option<RgbImage> {
    let (w, h) = (width as usize, height as usize);
    let (cw, ch) = (w.div_ceil(2), h.div_ceil(2));
    let (y_plane, rest) = bytes.split_at_checked(w * h)?;
    let (u_plane, v_plane) = rest.split_at_checked(cw * ch)?;
    if v_plane.len() != cw * ch {
        return None;
    }
    let mut rgb = Vec::with_capacity(w * h * 3);
    for row in 0..h {
        for col in 0..w {
            let y = 1.164_383 * (f32::from(y_plane[row * w + col]) - 16.0);
            let c = (row / 2) * cw + col / 2;
            let (u, v) = (f32::from(u_plane[c]) - 128.0, f32::from(v_plane[c]) - 128.0);
            let px = |x: f32| x.round().clamp(0.0, 255.0) as u8;
            rgb.extend_from_slice(&[
                px(y + 1.596_027 * v),
                px(y - 0.391_762 * u - 0.812_968 * v),
                px(y + 2.017_232 * u),
            ]);
        }
    }
    RgbImage::from_raw(width, height, rgb)
}

/// Raw frames of a fixed size read back to back from any reader (standard input, a pipe),
/// stamped at arrival. A stream that ends inside a frame yields a fault for that frame and
/// then ends cleanly.
pub struct RawSource<R> {
    reader: R,
    format: RawFormat,
    width: u32,
    height: u32,
    frame_bytes: usize,
    label: String,
    started: Instant,
    index: u64,
    ended: bool,
    failure: Option<SourceError>,
}

impl<R: Read + Send> RawSource<R> {
    /// Frames of `width x height` in `format` from `reader`, labelled `label` in reports.
    ///
    /// # Errors
    /// A zero side, or a frame too large to address.
    pub fn new(
        reader: R,
        format: RawFormat,
        width: u32,
        height: u32,
        label: impl Into<String>,
    ) -> Result<Self, SourceError> {
        let limits = ImageLimits::default();
        let frame_bytes = format
            .frame_bytes(width, height)
            .filter(|&n| n > 0 && width <= limits.max_width && height <= limits.max_height)
            .ok_or_else(|| {
                SourceError::Invalid(format!(
                    "raw frame size {width}x{height} is empty or too large"
                ))
            })?;
        Ok(Self {
            reader,
            format,
            width,
            height,
            frame_bytes,
            label: label.into(),
            started: Instant::now(),
            index: 0,
            ended: false,
            failure: None,
        })
    }
}

/// Reads until `buf` is full or the reader ends; returns the bytes read.
fn read_full(reader: &mut impl Read, buf: &mut [u8]) -> std::io::Result<usize> {
    let mut filled = 0;
    while filled < buf.len() {
        match reader.read(&mut buf[filled..]) {
            Ok(0) => break,
            Ok(n) => filled += n,
            Err(e) if e.kind() == ErrorKind::Interrupted => {}
            Err(e) => return Err(e),
        }
    }
    Ok(filled)
}

impl<R: Read + Send> FrameSource for RawSource<R> {
    fn next_frame(&mut self) -> Option<Result<Frame, FrameFault>> {
        if self.ended {
            return None;
        }
        let mut bytes = vec![0u8; self.frame_bytes];
        let got = match read_full(&mut self.reader, &mut bytes) {
            Ok(n) => n,
            Err(source) => {
                self.ended = true;
                self.failure = Some(SourceError::Io {
                    what: self.label.clone(),
                    source,
                });
                return None;
            }
        };
        let index = self.index;
        self.index += 1;
        let t_s = self.started.elapsed().as_secs_f64();
        if got < self.frame_bytes {
            self.ended = true;
            if got == 0 {
                return None;
            }
            return Some(Err(FrameFault {
                index,
                t_s,
                label: self.label.clone(),
                message: format!(
                    "the stream ended inside frame {index}: {got} of {} bytes",
                    self.frame_bytes
                ),
            }));
        }
        Some(match self.format.to_image(self.width, self.height, bytes) {
            Some(image) => Ok(Frame {
                index,
                t_s,
                label: self.label.clone(),
                arrived: Instant::now(),
                image,
            }),
            None => Err(FrameFault {
                index,
                t_s,
                label: self.label.clone(),
                message: "raw frame does not fit its size".into(),
            }),
        })
    }

    fn finish(&mut self) -> Result<(), SourceError> {
        self.failure.take().map_or(Ok(()), Err)
    }

    fn is_live(&self) -> bool {
        true
    }
}

/// What ffmpeg's `showinfo` says about one frame: its presentation time and size.
#[derive(Debug, Clone, Copy, PartialEq)]
struct FrameHeader {
    pts_time_s: Option<f64>,
    width: u32,
    height: u32,
}

/// Parses a `showinfo` line (`[Parsed_showinfo_1 @ 0x…] n: 0 pts: 0 pts_time:0 … s:768x576 …`).
fn parse_showinfo(line: &str) -> Option<FrameHeader> {
    if !line.contains("Parsed_showinfo") || !line.contains(" n:") {
        return None;
    }
    let field = |key: &str| {
        line.split_whitespace()
            .find_map(|t| t.strip_prefix(key))
            .filter(|v| !v.is_empty())
    };
    let (w, h) = field("s:")?.split_once('x')?;
    Some(FrameHeader {
        pts_time_s: field("pts_time:")
            .and_then(|v| v.parse().ok())
            .filter(|t: &f64| t.is_finite()),
        width: w.parse().ok()?,
        height: h.parse().ok()?,
    })
}

/// A video file, camera device or stream URL decoded by an `ffmpeg` child process.
pub struct FfmpegSource {
    child: Child,
    stdout: ChildStdout,
    headers: mpsc::Receiver<FrameHeader>,
    log: std::sync::Arc<std::sync::Mutex<VecDeque<String>>>,
    label: String,
    live: bool,
    started: Instant,
    index: u64,
    ended: bool,
    failure: Option<SourceError>,
}

impl FfmpegSource {
    /// Starts `ffmpeg` on `input` (a path, `/dev/videoN`, or a URL such as `rtsp://…`).
    ///
    /// # Errors
    /// [`SourceError::Ffmpeg`] when the `ffmpeg` program cannot be started (not installed:
    /// Debian's `ffmpeg` package provides it).
    pub fn open(input: &str) -> Result<Self, SourceError> {
        let device = input.starts_with("/dev/video");
        let live = device || input.contains("://");
        let mut command = Command::new("ffmpeg");
        command.args(["-hide_banner", "-nostats", "-nostdin", "-loglevel", "info"]);
        if device {
            command.args(["-f", "v4l2"]);
        }
        command
            .args(["-i", input, "-map", "0:v:0", "-fps_mode", "passthrough"])
            .args(["-vf", "format=rgb24,showinfo=checksum=0"])
            .args(["-f", "rawvideo", "-pix_fmt", "rgb24", "-"])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(Stdio::piped());
        let mut child = command.spawn().map_err(|e| {
            SourceError::Ffmpeg(format!(
                "cannot run `ffmpeg` ({e}); install it (Debian: apt-get install ffmpeg)"
            ))
        })?;
        let (Some(stdout), Some(stderr)) = (child.stdout.take(), child.stderr.take()) else {
            return Err(SourceError::Ffmpeg("no pipes to the ffmpeg process".into()));
        };
        let (tx, headers) = mpsc::channel();
        let log = std::sync::Arc::new(std::sync::Mutex::new(VecDeque::new()));
        let log_writer = std::sync::Arc::clone(&log);
        std::thread::spawn(move || {
            for line in BufReader::new(stderr).lines() {
                let Ok(line) = line else { break };
                match parse_showinfo(&line) {
                    Some(header) => {
                        if tx.send(header).is_err() {
                            break;
                        }
                    }
                    None => {
                        if let Ok(mut log) = log_writer.lock() {
                            if log.len() == 8 {
                                log.pop_front();
                            }
                            log.push_back(line);
                        }
                    }
                }
            }
        });
        Ok(Self {
            child,
            stdout,
            headers,
            log,
            label: Path::new(input)
                .file_name()
                .filter(|_| !input.contains("://"))
                .map_or_else(|| input.to_string(), |n| n.to_string_lossy().into_owned()),
            live,
            started: Instant::now(),
            index: 0,
            ended: false,
            failure: None,
        })
    }

    fn last_log(&self) -> String {
        self.log
            .lock()
            .map(|l| l.iter().cloned().collect::<Vec<_>>().join(" | "))
            .unwrap_or_default()
    }
}

impl FrameSource for FfmpegSource {
    fn next_frame(&mut self) -> Option<Result<Frame, FrameFault>> {
        if self.ended {
            return None;
        }
        // The header of a frame is logged before the frame is written; a closed channel is
        // the end of ffmpeg's output.
        let Ok(header) = self.headers.recv() else {
            self.ended = true;
            return None;
        };
        let index = self.index;
        self.index += 1;
        let t_s = match (self.live, header.pts_time_s) {
            (false, Some(t)) => t,
            _ => self.started.elapsed().as_secs_f64(),
        };
        let fault = |message: String| FrameFault {
            index,
            t_s,
            label: self.label.clone(),
            message,
        };
        let Some(n) = RawFormat::Rgb24
            .frame_bytes(header.width, header.height)
            .filter(|&n| n > 0)
        else {
            self.ended = true;
            self.failure = Some(SourceError::Ffmpeg(format!(
                "impossible frame size {}x{}",
                header.width, header.height
            )));
            return None;
        };
        let mut bytes = vec![0u8; n];
        match read_full(&mut self.stdout, &mut bytes) {
            Ok(got) if got == n => {}
            Ok(got) => {
                self.ended = true;
                return Some(Err(fault(format!(
                    "ffmpeg's output ended inside frame {index}: {got} of {n} bytes"
                ))));
            }
            Err(e) => {
                self.ended = true;
                self.failure = Some(SourceError::Io {
                    what: format!("ffmpeg output of {}", self.label),
                    source: e,
                });
                return None;
            }
        }
        Some(
            RawFormat::Rgb24
                .to_image(header.width, header.height, bytes)
                .map(|image| Frame {
                    index,
                    t_s,
                    label: self.label.clone(),
                    arrived: Instant::now(),
                    image,
                })
                .ok_or_else(|| fault("frame does not fit its size".into())),
        )
    }

    fn finish(&mut self) -> Result<(), SourceError> {
        if let Some(failure) = self.failure.take() {
            let _ = self.child.kill();
            let _ = self.child.wait();
            return Err(failure);
        }
        let status = self.child.wait().map_err(|e| SourceError::Io {
            what: "ffmpeg".into(),
            source: e,
        })?;
        if status.success() {
            Ok(())
        } else {
            Err(SourceError::Ffmpeg(format!(
                "{status} on {}: {}",
                self.label,
                self.last_log()
            )))
        }
    }

    fn is_live(&self) -> bool {
        self.live
    }
}

impl Drop for FfmpegSource {
    fn drop(&mut self) {
        if self.child.try_wait().ok().flatten().is_none() {
            let _ = self.child.kill();
            let _ = self.child.wait();
        }
    }
}

/// An error message on one line (decoders' messages may end in or contain newlines).
pub(crate) fn one_line(message: &str) -> String {
    message.split_whitespace().collect::<Vec<_>>().join(" ")
}

fn check_fps(fps: f64) -> Result<(), SourceError> {
    if fps.is_finite() && fps > 0.0 {
        Ok(())
    } else {
        Err(SourceError::Invalid(format!(
            "frame rate {fps} must be positive"
        )))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn showinfo_lines_give_time_and_size() {
        let line = "[Parsed_showinfo_1 @ 0x5557375ce580] n:   3 pts:  12012 pts_time:0.4004  \
                    pos: 0 fmt:rgb24 sar:0/1 s:768x576 i:P iskey:1 type:I";
        assert_eq!(
            parse_showinfo(line),
            Some(FrameHeader {
                pts_time_s: Some(0.4004),
                width: 768,
                height: 576
            })
        );
        let no_pts = "[Parsed_showinfo_1 @ 0x1] n: 0 pts: NOPTS pts_time:NOPTS s:4x2";
        assert_eq!(parse_showinfo(no_pts).map(|h| h.pts_time_s), Some(None));
        assert_eq!(parse_showinfo("Input #0, png_pipe, from 'x.png':"), None);
        assert_eq!(parse_showinfo("[Parsed_showinfo_1 @ 0x1] n: 0 s:axb"), None);
    }

    #[test]
    fn raw_frames_are_read_back_to_back_and_a_cut_frame_is_a_fault() {
        let (w, h) = (3u32, 2u32);
        let mut bytes: Vec<u8> = (0..18).collect();
        bytes.extend(100..118);
        bytes.extend([7u8; 5]); // a third frame cut after 5 bytes
        let mut source =
            RawSource::new(std::io::Cursor::new(bytes), RawFormat::Rgb24, w, h, "stdin").unwrap();
        let first = source.next_frame().unwrap().unwrap();
        assert_eq!(first.index, 0);
        assert_eq!(first.image.to_rgb8().get_pixel(1, 0).0, [3, 4, 5]);
        let second = source.next_frame().unwrap().unwrap();
        assert_eq!(second.image.to_rgb8().get_pixel(2, 1).0, [115, 116, 117]);
        let cut = source.next_frame().unwrap().unwrap_err();
        assert_eq!(cut.index, 2);
        assert!(cut.message.contains("5 of 18 bytes"), "{}", cut.message);
        assert!(source.next_frame().is_none());
        assert!(source.finish().is_ok());
    }

    #[test]
    fn yuv420p_of_grey_and_of_primaries() {
        // Odd size: chroma planes of ceil(3/2) x ceil(3/2).
        let (w, h) = (3u32, 3u32);
        assert_eq!(RawFormat::Yuv420p.frame_bytes(w, h), Some(9 + 4 + 4));
        // Limited-range black (16), white (235) and mid grey.
        for (y, rgb) in [(16u8, 0u8), (235, 255), (126, 128)] {
            let mut bytes = vec![y; 9];
            bytes.extend([128u8; 8]);
            let img = yuv420p_to_rgb(w, h, &bytes).unwrap();
            assert!(
                img.pixels().all(|p| p.0 == [rgb; 3]),
                "{y}: {:?}",
                img.get_pixel(0, 0)
            );
        }
        // BT.601 red: Y 81, U 90, V 240 gives (255, 0, 0) within rounding.
        let mut bytes = vec![81u8; 9];
        bytes.extend([90u8; 4]);
        bytes.extend([240u8; 4]);
        let p = yuv420p_to_rgb(w, h, &bytes).unwrap().get_pixel(2, 2).0;
        assert!(p[0] >= 254 && p[1] <= 1 && p[2] <= 1, "{p:?}");
        assert!(yuv420p_to_rgb(w, h, &bytes[..16]).is_none());
    }

    #[test]
    fn impossible_sources_are_errors() {
        let empty = std::io::Cursor::new(Vec::new());
        assert!(RawSource::new(empty.clone(), RawFormat::Rgb24, 0, 10, "-").is_err());
        assert!(RawSource::new(empty, RawFormat::Yuv420p, u32::MAX, u32::MAX, "-").is_err());
        assert!(
            FolderSource::open(Path::new("/nonexistent"), 10.0, ImageLimits::default()).is_err()
        );
        assert!(FolderSource::open(Path::new("."), 0.0, ImageLimits::default()).is_err());
    }
}
