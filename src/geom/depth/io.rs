//! Depth images on disk: a 16-bit grayscale PNG in millimetres (the convention of most
//! depth datasets and of `ControlNet`'s depth pipelines) plus a JSON sidecar with the camera.
//!
//! Encoding: `mm = round(depth · 1000)` (half away from zero); 0 means "no depth"; a
//! positive depth that would round to 0 is stored as 1 mm so it stays valid; depths
//! beyond 65.535 m clamp to 65535. Decoding gives `mm / 1000` m, so a round trip is exact
//! to 0.5 mm. The sidecar `X.json` beside `X.png` holds `{format, version, depth_unit_m,
//! camera}` with [`Camera`]'s serde form (intrinsics and camera-to-world pose).

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::DepthImage;
use crate::cloud::io::{IoError, IoErrorKind, atomic_write};
use crate::geom::camera::Camera;

/// Metres per PNG unit.
pub const DEPTH_UNIT_M: f32 = 0.001;
/// Value of the sidecar's `format` field.
pub const SIDECAR_FORMAT: &str = "tosc-depth";
/// Version of the sidecar schema.
pub const SIDECAR_VERSION: u32 = 1;

/// The JSON sidecar of a depth PNG.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthSidecar {
    /// Always [`SIDECAR_FORMAT`].
    pub format: String,
    /// Schema version, [`SIDECAR_VERSION`].
    pub version: u32,
    /// Metres per PNG unit, [`DEPTH_UNIT_M`].
    pub depth_unit_m: f32,
    /// Intrinsics and pose of the camera that took the image.
    pub camera: Camera,
}

/// The sidecar path for a depth PNG: same name, `.json` extension.
#[must_use]
pub fn sidecar_path(png_path: &Path) -> PathBuf {
    png_path.with_extension("json")
}

/// Millimetres for a depth in metres (see the module docs for rounding and clamping).
#[must_use]
pub fn encode_mm(depth_m: f32) -> u16 {
    if depth_m.is_nan() || depth_m <= 0.0 {
        return 0;
    }
    (depth_m / DEPTH_UNIT_M)
        .round()
        .clamp(1.0, f32::from(u16::MAX)) as u16
}

/// Writes `image` as a 16-bit millimetre PNG at `png_path` and the camera as its JSON
/// sidecar ([`sidecar_path`]), each atomically (a failed write leaves no partial file).
///
/// # Errors
/// An [`IoError`] naming the file that failed; [`IoErrorKind::Invalid`] when the image
/// size differs from the camera's or the depth buffer from the image size.
pub fn write_depth(png_path: &Path, image: &DepthImage, camera: &Camera) -> Result<(), IoError> {
    let (w, h) = (image.width, image.height);
    if image.depth.len() != w as usize * h as usize {
        return Err(IoError::new(
            png_path,
            IoErrorKind::Invalid(format!(
                "depth buffer holds {} values for a {w}x{h} image",
                image.depth.len()
            )),
        ));
    }
    if (camera.intrinsics.width, camera.intrinsics.height) != (w, h) {
        return Err(IoError::new(
            png_path,
            IoErrorKind::Invalid(format!(
                "image is {w}x{h} but the camera is {}x{}",
                camera.intrinsics.width, camera.intrinsics.height
            )),
        ));
    }
    // PNG stores 16-bit samples big-endian.
    let data: Vec<u8> = image
        .depth
        .iter()
        .flat_map(|&d| encode_mm(d).to_be_bytes())
        .collect();
    atomic_write(png_path, |out| {
        let mut enc = ::png::Encoder::new(out, w, h);
        enc.set_color(::png::ColorType::Grayscale);
        enc.set_depth(::png::BitDepth::Sixteen);
        let mut writer = enc.write_header().map_err(std::io::Error::other)?;
        writer
            .write_image_data(&data)
            .map_err(std::io::Error::other)?;
        writer.finish().map_err(std::io::Error::other)
    })?;
    let sidecar = DepthSidecar {
        format: SIDECAR_FORMAT.into(),
        version: SIDECAR_VERSION,
        depth_unit_m: DEPTH_UNIT_M,
        camera: *camera,
    };
    let json_path = sidecar_path(png_path);
    atomic_write(&json_path, |out| {
        serde_json::to_writer_pretty(&mut *out, &sidecar).map_err(std::io::Error::other)?;
        out.write_all(b"\n")
    })
}

/// Reads a 16-bit grayscale millimetre PNG, and its sidecar camera when the sidecar
/// exists. The image has no face ids.
///
/// # Errors
/// An [`IoError`] naming the file: unreadable, not a 16-bit single-channel PNG, a
/// malformed or foreign sidecar, or a sidecar whose camera size differs from the image.
pub fn read_depth(png_path: &Path) -> Result<(DepthImage, Option<Camera>), IoError> {
    let (w, h, samples) = crate::cloud::io::png::read_gray16(png_path)?;
    let depth = samples
        .into_iter()
        .map(|v| f32::from(v) * DEPTH_UNIT_M)
        .collect::<Vec<f32>>();
    let image = DepthImage {
        width: w,
        height: h,
        depth,
        face: None,
    };
    let json_path = sidecar_path(png_path);
    let camera = match std::fs::read(&json_path) {
        Ok(text) => Some(parse_sidecar(&json_path, &text, w, h)?),
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => None,
        Err(e) => return Err(IoError::new(&json_path, e)),
    };
    Ok((image, camera))
}

fn parse_sidecar(path: &Path, text: &[u8], w: u32, h: u32) -> Result<Camera, IoError> {
    let sidecar: DepthSidecar = serde_json::from_slice(text)
        .map_err(|e| IoError::malformed(path, "depth sidecar JSON", e))?;
    if sidecar.format != SIDECAR_FORMAT || sidecar.version != SIDECAR_VERSION {
        return Err(IoError::new(
            path,
            IoErrorKind::Invalid(format!(
                "expected a {SIDECAR_FORMAT:?} sidecar version {SIDECAR_VERSION}, got {:?} version {}",
                sidecar.format, sidecar.version
            )),
        ));
    }
    if (sidecar.depth_unit_m - DEPTH_UNIT_M).abs() > f32::EPSILON {
        return Err(IoError::new(
            path,
            IoErrorKind::Invalid(format!(
                "depth unit {} m is not supported (expected {DEPTH_UNIT_M})",
                sidecar.depth_unit_m
            )),
        ));
    }
    let k = sidecar.camera.intrinsics;
    if (k.width, k.height) != (w, h) {
        return Err(IoError::new(
            path,
            IoErrorKind::Invalid(format!(
                "camera is {}x{} but the depth PNG is {w}x{h}",
                k.width, k.height
            )),
        ));
    }
    Ok(sidecar.camera)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn encoding_rounds_and_clamps() {
        assert_eq!(encode_mm(0.0), 0);
        assert_eq!(encode_mm(-1.0), 0);
        assert_eq!(encode_mm(f32::NAN), 0);
        assert_eq!(encode_mm(0.0001), 1);
        assert_eq!(encode_mm(0.4996), 500);
        assert_eq!(encode_mm(1.2344), 1234);
        assert_eq!(encode_mm(70.0), u16::MAX);
        assert_eq!(encode_mm(f32::INFINITY), u16::MAX);
    }
}
