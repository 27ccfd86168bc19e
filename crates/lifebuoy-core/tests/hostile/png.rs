//! Hand-built PNG files for the hostile-input tests: any header (even one no encoder would
//! write), palettes, and uncompressed ("stored") zlib data, with correct CRCs, so the decoder
//! gets past the checksums to the part under test. Also [`jpeg_claiming`], a real JPEG with a
//! lying frame header.

#![allow(dead_code)]

/// CRC-32 (ISO-HDLC, as PNG chunks use).
pub fn crc32(bytes: &[u8]) -> u32 {
    let mut crc = 0xffff_ffffu32;
    for &b in bytes {
        crc ^= u32::from(b);
        for _ in 0..8 {
            let mask = (crc & 1).wrapping_neg();
            crc = (crc >> 1) ^ (0xedb8_8320 & mask);
        }
    }
    !crc
}

fn adler32(bytes: &[u8]) -> u32 {
    let (mut a, mut b) = (1u32, 0u32);
    for &x in bytes {
        a = (a + u32::from(x)) % 65521;
        b = (b + a) % 65521;
    }
    (b << 16) | a
}

/// zlib stream of `data` in stored (uncompressed) deflate blocks.
pub fn zlib_stored(data: &[u8]) -> Vec<u8> {
    let mut out = vec![0x78, 0x01];
    let mut chunks = data.chunks(65535).peekable();
    if chunks.peek().is_none() {
        out.extend_from_slice(&[1, 0, 0, 0xff, 0xff]);
    }
    while let Some(chunk) = chunks.next() {
        out.push(u8::from(chunks.peek().is_none()));
        let len = chunk.len() as u16;
        out.extend_from_slice(&len.to_le_bytes());
        out.extend_from_slice(&(!len).to_le_bytes());
        out.extend_from_slice(chunk);
    }
    out.extend_from_slice(&adler32(data).to_be_bytes());
    out
}

/// One chunk: length, type, data, CRC.
pub fn chunk(kind: &[u8; 4], data: &[u8]) -> Vec<u8> {
    let mut out = (data.len() as u32).to_be_bytes().to_vec();
    let mut body = kind.to_vec();
    body.extend_from_slice(data);
    out.extend_from_slice(&body);
    out.extend_from_slice(&crc32(&body).to_be_bytes());
    out
}

/// IHDR data: width, height, bit depth, colour type (0 grey, 2 RGB, 3 palette, 4 grey+alpha,
/// 6 RGBA), compression 0, filter 0, no interlace.
pub fn ihdr(width: u32, height: u32, bit_depth: u8, color_type: u8) -> Vec<u8> {
    let mut d = width.to_be_bytes().to_vec();
    d.extend_from_slice(&height.to_be_bytes());
    d.extend_from_slice(&[bit_depth, color_type, 0, 0, 0]);
    d
}

/// A complete PNG: signature, IHDR, the extra chunks, one IDAT of `raw` scanlines (each row
/// starts with its filter byte) stored uncompressed, IEND.
pub fn png(header: &[u8], extra: &[Vec<u8>], raw: &[u8]) -> Vec<u8> {
    let mut out = b"\x89PNG\r\n\x1a\n".to_vec();
    out.extend(chunk(b"IHDR", header));
    for c in extra {
        out.extend_from_slice(c);
    }
    out.extend(chunk(b"IDAT", &zlib_stored(raw)));
    out.extend(chunk(b"IEND", &[]));
    out
}

/// Scanlines of a `width x height` image with `bytes_per_row` bytes per row, filter 0, filled
/// by `pixel(row, byte)`.
pub fn rows(height: usize, bytes_per_row: usize, pixel: impl Fn(usize, usize) -> u8) -> Vec<u8> {
    let mut raw = Vec::with_capacity(height * (bytes_per_row + 1));
    for r in 0..height {
        raw.push(0);
        raw.extend((0..bytes_per_row).map(|b| pixel(r, b)));
    }
    raw
}

/// An 8x8 baseline JPEG (the `image` crate's encoder) whose frame header (SOF0) claims
/// `width` x `height` instead: the decoder reads the size before any pixel.
pub fn jpeg_claiming(width: u16, height: u16) -> Vec<u8> {
    let mut jpeg = Vec::new();
    image::DynamicImage::new_rgb8(8, 8)
        .write_to(
            &mut std::io::Cursor::new(&mut jpeg),
            image::ImageFormat::Jpeg,
        )
        .unwrap();
    // SOF0: ff c0, length (2), precision (1), height (2), width (2), big-endian.
    let sof = jpeg.windows(2).position(|w| w == [0xff, 0xc0]).unwrap();
    jpeg[sof + 5..sof + 7].copy_from_slice(&height.to_be_bytes());
    jpeg[sof + 7..sof + 9].copy_from_slice(&width.to_be_bytes());
    jpeg
}
