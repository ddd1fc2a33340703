//! PNG images: the one decoder of the crate (`png`), for the colour images and masks an
//! import or an external program writes, the renderer's golden images and the depth view's
//! 16-bit millimetre PNGs. Errors name the file.

use std::io::Cursor;
use std::path::Path;

use super::{IoError, IoErrorKind};

/// Decodes the first frame of `path` with `transformations`: its info and its bytes.
fn decode(
    path: &Path,
    transformations: ::png::Transformations,
) -> Result<(::png::OutputInfo, Vec<u8>), IoError> {
    let bytes = std::fs::read(path).map_err(|e| IoError::new(path, e))?;
    let bad = |d: String| IoError::malformed(path, "PNG", d);
    let mut decoder = ::png::Decoder::new(Cursor::new(bytes));
    decoder.set_transformations(transformations);
    let mut reader = decoder.read_info().map_err(|e| bad(e.to_string()))?;
    let size = reader
        .output_buffer_size()
        .ok_or_else(|| bad("image too large".into()))?;
    let mut buf = vec![0u8; size];
    let info = reader
        .next_frame(&mut buf)
        .map_err(|e| bad(e.to_string()))?;
    buf.truncate(info.buffer_size());
    Ok((info, buf))
}

/// Reads a PNG as 8-bit RGBA, `(width, height, rgba)`: grey, grey + alpha, RGB and indexed
/// colour are expanded, 16-bit samples reduced to their high byte.
///
/// # Errors
/// An [`IoError`] naming the file: unreadable or not a PNG.
pub fn read_rgba8(path: &Path) -> Result<(u32, u32, Vec<u8>), IoError> {
    let (info, data) = decode(
        path,
        ::png::Transformations::EXPAND | ::png::Transformations::STRIP_16,
    )?;
    let (w, h) = (info.width, info.height);
    let channels = match info.color_type {
        ::png::ColorType::Grayscale => 1,
        ::png::ColorType::GrayscaleAlpha => 2,
        ::png::ColorType::Rgb => 3,
        ::png::ColorType::Rgba => 4,
        ::png::ColorType::Indexed => {
            return Err(IoError::malformed(
                path,
                "PNG",
                "indexed colour left after expansion",
            ));
        }
    };
    let mut rgba = Vec::with_capacity(w as usize * h as usize * 4);
    for px in data.chunks_exact(channels) {
        let (rgb, a) = match channels {
            1 => ([px[0]; 3], 255),
            2 => ([px[0]; 3], px[1]),
            3 => ([px[0], px[1], px[2]], 255),
            _ => ([px[0], px[1], px[2]], px[3]),
        };
        rgba.extend_from_slice(&[rgb[0], rgb[1], rgb[2], a]);
    }
    if rgba.len() != w as usize * h as usize * 4 {
        return Err(IoError::new(
            path,
            IoErrorKind::Invalid(format!("{} bytes for a {w}x{h} image", rgba.len())),
        ));
    }
    Ok((w, h, rgba))
}

/// Reads a 16-bit single-channel PNG, `(width, height, samples)`.
///
/// # Errors
/// An [`IoError`] naming the file: unreadable, not a PNG, or not 16-bit grayscale.
pub fn read_gray16(path: &Path) -> Result<(u32, u32, Vec<u16>), IoError> {
    let (info, data) = decode(path, ::png::Transformations::IDENTITY)?;
    let (w, h) = (info.width, info.height);
    if (info.color_type, info.bit_depth) != (::png::ColorType::Grayscale, ::png::BitDepth::Sixteen)
    {
        return Err(IoError::new(
            path,
            IoErrorKind::Invalid(format!(
                "a depth PNG must be 16-bit grayscale, this one is {:?} {:?}",
                info.bit_depth, info.color_type
            )),
        ));
    }
    let samples: Vec<u16> = data
        .chunks_exact(2)
        .map(|b| u16::from_be_bytes([b[0], b[1]]))
        .collect();
    if samples.len() != w as usize * h as usize {
        return Err(IoError::malformed(
            path,
            "PNG",
            format!("{} samples for a {w}x{h} image", samples.len()),
        ));
    }
    Ok((w, h, samples))
}
