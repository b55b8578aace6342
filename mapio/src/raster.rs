//! Decoding the map image: PGM (binary P5 and plain P2) and PNG, 8-bit samples only.

use std::path::Path;

use crate::error::ImportError;

/// Largest image accepted, pixels (10 000 × 10 000: a 500 m building at 5 cm).
pub const MAX_PIXELS: usize = 100_000_000;

/// An 8-bit image, first row at the top (as stored).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Raster {
    pub width: usize,
    pub height: usize,
    /// Samples per pixel: 1 grey, 2 grey + alpha, 3 RGB, 4 RGBA.
    pub channels: usize,
    pub data: Vec<u8>,
}

impl Raster {
    /// Colour channels of pixel (`col`, `row`) averaged (0 black … 255 white), and its alpha.
    pub fn shade_and_alpha(&self, col: usize, row: usize) -> (f64, Option<u8>) {
        let k = (row * self.width + col) * self.channels;
        let px = &self.data[k..k + self.channels];
        match self.channels {
            1 => (px[0] as f64, None),
            2 => (px[0] as f64, Some(px[1])),
            3 => ((px[0] as f64 + px[1] as f64 + px[2] as f64) / 3.0, None),
            _ => (
                (px[0] as f64 + px[1] as f64 + px[2] as f64) / 3.0,
                Some(px[3]),
            ),
        }
    }
}

/// Decodes `bytes` read from `path` (the path names the file in errors), by content: a PNG
/// signature or a PGM magic number.
pub fn decode(bytes: &[u8], path: &Path) -> Result<Raster, ImportError> {
    if bytes.starts_with(b"\x89PNG\r\n\x1a\n") {
        return decode_png(bytes, path);
    }
    match bytes.get(..2) {
        Some(b"P5") | Some(b"P2") => decode_pgm(bytes, path),
        Some(b"P1") | Some(b"P4") => Err(unsupported(
            path,
            "a bitmap PBM (P1/P4); save the map as an 8-bit PGM or PNG",
        )),
        Some(b"P3") | Some(b"P6") => Err(unsupported(
            path,
            "a colour PPM (P3/P6); save the map as an 8-bit grey PGM or PNG",
        )),
        _ => Err(unsupported(
            path,
            "neither a PGM (P5/P2) nor a PNG by its first bytes",
        )),
    }
}

fn unsupported(path: &Path, what: &str) -> ImportError {
    ImportError::UnsupportedFormat {
        path: path.to_path_buf(),
        what: what.to_string(),
    }
}

fn malformed(path: &Path, reason: impl Into<String>) -> ImportError {
    ImportError::Malformed {
        path: path.to_path_buf(),
        reason: reason.into(),
    }
}

fn check_size(width: usize, height: usize, path: &Path) -> Result<(), ImportError> {
    if width == 0 || height == 0 {
        return Err(malformed(
            path,
            format!("the image is {width} x {height} pixels"),
        ));
    }
    if width.saturating_mul(height) > MAX_PIXELS {
        return Err(ImportError::TooLarge {
            path: path.to_path_buf(),
            reason: format!("{width} x {height} pixels, more than the {MAX_PIXELS} accepted"),
        });
    }
    Ok(())
}

/// PGM header tokens: magic, width, height, maxval, each separated by whitespace, with `#`
/// comments to the end of the line. Returns the tokens and the offset after the single
/// whitespace byte that ends the header.
fn pgm_header(bytes: &[u8], path: &Path) -> Result<([usize; 3], usize), ImportError> {
    let mut pos = 2;
    let mut vals = [0usize; 3];
    for (k, name) in ["width", "height", "maxval"].iter().enumerate() {
        loop {
            match bytes.get(pos) {
                Some(b'#') => {
                    while bytes.get(pos).is_some_and(|&c| c != b'\n') {
                        pos += 1;
                    }
                }
                Some(c) if c.is_ascii_whitespace() => pos += 1,
                _ => break,
            }
        }
        let start = pos;
        while bytes.get(pos).is_some_and(|c| c.is_ascii_digit()) {
            pos += 1;
        }
        let text = std::str::from_utf8(&bytes[start..pos]).unwrap_or("");
        vals[k] = text
            .parse::<usize>()
            .map_err(|_| malformed(path, format!("PGM header: no valid {name}")))?;
    }
    // Exactly one whitespace byte separates the header from binary data.
    match bytes.get(pos) {
        Some(c) if c.is_ascii_whitespace() => Ok((vals, pos + 1)),
        _ => Err(malformed(path, "PGM header: no whitespace after maxval")),
    }
}

fn decode_pgm(bytes: &[u8], path: &Path) -> Result<Raster, ImportError> {
    let ([width, height, maxval], start) = pgm_header(bytes, path)?;
    if maxval == 0 || maxval > 65535 {
        return Err(malformed(
            path,
            format!("PGM maxval {maxval} (must be 1..=65535)"),
        ));
    }
    if maxval > 255 {
        return Err(ImportError::UnsupportedDepth {
            path: path.to_path_buf(),
            what: format!("16-bit PGM (maxval {maxval})"),
        });
    }
    check_size(width, height, path)?;
    let n = width * height;
    let raw: Vec<u8> = if bytes[1] == b'5' {
        let body = &bytes[start..];
        if body.len() < n {
            return Err(malformed(
                path,
                format!("truncated: {} of {n} pixel bytes", body.len()),
            ));
        }
        body[..n].to_vec()
    } else {
        let text = std::str::from_utf8(&bytes[start..])
            .map_err(|_| malformed(path, "plain PGM (P2) with non-text data"))?;
        let mut out = Vec::with_capacity(n);
        for tok in text.split_ascii_whitespace().take(n) {
            let v: usize = tok
                .parse()
                .map_err(|_| malformed(path, format!("plain PGM: `{tok}` is not a sample")))?;
            if v > maxval {
                return Err(malformed(
                    path,
                    format!("plain PGM: sample {v} above maxval {maxval}"),
                ));
            }
            out.push(v as u8);
        }
        if out.len() < n {
            return Err(malformed(
                path,
                format!("truncated: {} of {n} samples", out.len()),
            ));
        }
        out
    };
    // A maxval below 255 is a scale, not a value: 0..maxval spans black to white.
    let data = if maxval == 255 {
        raw
    } else {
        raw.iter()
            .map(|&v| ((v.min(maxval as u8) as usize * 255 + maxval / 2) / maxval) as u8)
            .collect()
    };
    Ok(Raster {
        width,
        height,
        channels: 1,
        data,
    })
}

fn decode_png(bytes: &[u8], path: &Path) -> Result<Raster, ImportError> {
    use image::{ColorType, ImageDecoder};
    let decoder = image::codecs::png::PngDecoder::new(std::io::Cursor::new(bytes))
        .map_err(|e| malformed(path, format!("PNG: {e}")))?;
    let (w, h) = decoder.dimensions();
    check_size(w as usize, h as usize, path)?;
    let color = decoder.color_type();
    let channels = match color {
        ColorType::L8 => 1,
        ColorType::La8 => 2,
        ColorType::Rgb8 => 3,
        ColorType::Rgba8 => 4,
        ColorType::L16 | ColorType::La16 | ColorType::Rgb16 | ColorType::Rgba16 => {
            return Err(ImportError::UnsupportedDepth {
                path: path.to_path_buf(),
                what: format!("16-bit PNG ({color:?})"),
            })
        }
        other => return Err(unsupported(path, &format!("PNG colour type {other:?}"))),
    };
    let mut data = vec![0u8; decoder.total_bytes() as usize];
    decoder
        .read_image(&mut data)
        .map_err(|e| malformed(path, format!("PNG: {e}")))?;
    Ok(Raster {
        width: w as usize,
        height: h as usize,
        channels,
        data,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn p() -> &'static Path {
        Path::new("m.pgm")
    }

    #[test]
    fn binary_and_plain_pgm_with_comments_decode_to_the_same_samples() {
        let mut p5 = b"P5\n# a comment\n3 2\n# another\n255\n".to_vec();
        p5.extend_from_slice(&[0, 128, 255, 254, 205, 1]);
        let a = decode(&p5, p()).unwrap();
        let b = decode(b"P2 3 2 255\n0 128 255\n254 205 1\n", p()).unwrap();
        assert_eq!(a, b);
        assert_eq!((a.width, a.height, a.channels), (3, 2, 1));
        assert_eq!(a.shade_and_alpha(1, 0), (128.0, None));
        assert_eq!(a.shade_and_alpha(0, 1), (254.0, None));
    }

    #[test]
    fn a_small_maxval_is_rescaled_to_8_bits() {
        let r = decode(b"P2 3 1 15\n0 15 8\n", p()).unwrap();
        assert_eq!(r.data, vec![0, 255, 136]);
    }

    #[test]
    fn png_grey_and_rgba_decode() {
        let mut buf = Vec::new();
        let img = image::GrayImage::from_raw(2, 1, vec![10, 200]).unwrap();
        img.write_to(&mut std::io::Cursor::new(&mut buf), image::ImageFormat::Png)
            .unwrap();
        let r = decode(&buf, Path::new("m.png")).unwrap();
        assert_eq!(
            (r.width, r.height, r.channels, r.data.clone()),
            (2, 1, 1, vec![10, 200])
        );
        let mut buf = Vec::new();
        let img = image::RgbaImage::from_raw(1, 1, vec![30, 60, 90, 0]).unwrap();
        img.write_to(&mut std::io::Cursor::new(&mut buf), image::ImageFormat::Png)
            .unwrap();
        let r = decode(&buf, Path::new("m.png")).unwrap();
        assert_eq!(r.shade_and_alpha(0, 0), (60.0, Some(0)));
    }

    #[test]
    fn unsupported_and_broken_images_say_what_is_wrong() {
        let e = decode(b"P5 2 2 65535\n\0\0\0\0\0\0\0\0", p()).unwrap_err();
        assert!(matches!(e, ImportError::UnsupportedDepth { .. }), "{e}");
        assert!(
            e.to_string()
                .contains("m.pgm: unsupported depth: 16-bit PGM (maxval 65535)"),
            "{e}"
        );
        let mut buf = Vec::new();
        let img = image::ImageBuffer::<image::Luma<u16>, _>::from_raw(1, 1, vec![7u16]).unwrap();
        img.write_to(&mut std::io::Cursor::new(&mut buf), image::ImageFormat::Png)
            .unwrap();
        let e = decode(&buf, Path::new("m.png")).unwrap_err();
        assert!(
            e.to_string()
                .contains("m.png: unsupported depth: 16-bit PNG"),
            "{e}"
        );
        let e = decode(b"P6 1 1 255\n\0\0\0", p()).unwrap_err();
        assert!(e.to_string().contains("colour PPM"), "{e}");
        let e = decode(b"GIF89a", p()).unwrap_err();
        assert!(matches!(e, ImportError::UnsupportedFormat { .. }), "{e}");
        let e = decode(b"P5 4 4 255\n\0\0", p()).unwrap_err();
        assert!(e.to_string().contains("truncated: 2 of 16"), "{e}");
        let e = decode(b"P5 4 x 255\n", p()).unwrap_err();
        assert!(e.to_string().contains("no valid height"), "{e}");
        let e = decode(b"P2 2 1 9\n3 12\n", p()).unwrap_err();
        assert!(e.to_string().contains("sample 12 above maxval 9"), "{e}");
        let e = decode(b"P5 0 4 255\n", p()).unwrap_err();
        assert!(e.to_string().contains("0 x 4"), "{e}");
        let e = decode(b"P5 100000 100000 255\n", p()).unwrap_err();
        assert!(matches!(e, ImportError::TooLarge { .. }), "{e}");
        let e = decode(b"\x89PNG\r\n\x1a\nbroken", Path::new("m.png")).unwrap_err();
        assert!(matches!(e, ImportError::Malformed { .. }), "{e}");
    }
}
