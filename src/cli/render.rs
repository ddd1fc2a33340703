//! `tosc render`: clouds and meshes into one PNG, offscreen, with no window or display.

use std::path::{Path, PathBuf};

use anyhow::Context;
use clap::Args;
use serde::Serialize;

use super::GlobalArgs;
use super::common::{emit, load};
use crate::cloud::io::{Geometry, atomic_write};
use crate::render::camera::CameraSpec;
use crate::render::color::{ColorBy, ColorMap, Legend, parse_hex};
use crate::render::legend::draw_legend;
use crate::render::scene::{Style, compose};
use crate::render::{Edl, Offscreen, PointShading, PointSize, Preset, SceneOptions, Shading, View};

/// Arguments of `tosc render`.
#[derive(Debug, Args)]
#[allow(clippy::struct_excessive_bools)] // command-line switches
pub struct RenderArgs {
    /// Clouds and meshes to draw together (PLY, PCD, XYZ, NPY, NPZ, OBJ, STL, glTF/GLB).
    #[arg(required = true, value_name = "FILE")]
    pub files: Vec<PathBuf>,
    /// The PNG to write.
    #[arg(short, long, value_name = "OUT.png")]
    pub output: PathBuf,
    /// Colour by: an attribute (label, mask or scalar), `part` (mesh part labels), rgb,
    /// normal, x, y, z, none, or #rrggbb. Default: file colours, one palette colour per
    /// file when there are several.
    #[arg(long, value_name = "ATTR")]
    pub color_by: Option<ColorBy>,
    /// Camera: a preset (front, back, side, left, top, bottom, iso), a JSON file, or
    /// inline JSON ({"orbit": ...}, {"pinhole": ...}, a depth PNG's sidecar).
    #[arg(long, default_value = "iso", value_name = "PRESET|JSON")]
    pub camera: String,
    /// Image size, `WxH` (default 800x600, or a pinhole camera's own size).
    #[arg(long, value_name = "WxH", value_parser = parse_size)]
    pub size: Option<(u32, u32)>,
    /// Colour map for scalars: viridis or turbo.
    #[arg(long, default_value = "viridis")]
    pub colormap: ColorMap,
    /// Scalar range mapped to the colour map, MIN,MAX (default: the data's).
    #[arg(long, value_name = "MIN,MAX", value_parser = parse_range)]
    pub range: Option<(f32, f32)>,
    /// Point diameter in pixels.
    #[arg(long, default_value_t = 3.0, value_name = "PX")]
    pub point_size: f32,
    /// Point diameter in metres instead (splats shrink with distance).
    #[arg(long, value_name = "M")]
    pub point_metres: Option<f32>,
    /// Shade points as small spheres.
    #[arg(long)]
    pub spheres: bool,
    /// Flat-shade meshes (one normal per face).
    #[arg(long)]
    pub flat: bool,
    /// Mesh opacity, 0..1 (translucent meshes are drawn over everything opaque).
    #[arg(long, default_value_t = 1.0)]
    pub opacity: f32,
    /// Eye-dome lighting strength (default on when a cloud is drawn; 0 turns it off).
    #[arg(long, value_name = "S")]
    pub edl: Option<f32>,
    /// Draw a ground grid under the scene.
    #[arg(long)]
    pub grid: bool,
    /// Draw the world axes at the origin (x red, y green, z blue).
    #[arg(long)]
    pub axes: bool,
    /// Leave the legend out.
    #[arg(long)]
    pub no_legend: bool,
    /// Background colour.
    #[arg(long, default_value = "#ffffff", value_parser = parse_hex)]
    pub background: [u8; 3],
    /// Also write the exact camera used as JSON ({"pinhole": ...}), to repeat the picture
    /// with --camera.
    #[arg(long, value_name = "PATH")]
    pub save_camera: Option<PathBuf>,
}

fn parse_size(s: &str) -> Result<(u32, u32), String> {
    let (w, h) = s
        .split_once(['x', 'X'])
        .ok_or_else(|| format!("expected WxH, got {s:?}"))?;
    let num = |t: &str| {
        t.trim()
            .parse::<u32>()
            .ok()
            .filter(|&v| v > 0)
            .ok_or_else(|| format!("expected WxH with positive integers, got {s:?}"))
    };
    Ok((num(w)?, num(h)?))
}

fn parse_range(s: &str) -> Result<(f32, f32), String> {
    let (a, b) = s
        .split_once(',')
        .ok_or_else(|| format!("expected MIN,MAX, got {s:?}"))?;
    let num = |t: &str| {
        t.trim()
            .parse::<f32>()
            .ok()
            .filter(|v| v.is_finite())
            .ok_or_else(|| format!("expected MIN,MAX as numbers, got {s:?}"))
    };
    let (lo, hi) = (num(a)?, num(b)?);
    if hi > lo {
        Ok((lo, hi))
    } else {
        Err(format!("MAX must exceed MIN, got {s:?}"))
    }
}

/// A preset name, inline JSON, or a JSON file.
fn camera_spec(arg: &str) -> anyhow::Result<CameraSpec> {
    if let Ok(p) = arg.parse::<Preset>() {
        return Ok(CameraSpec::Preset(p));
    }
    if arg.trim_start().starts_with('{') {
        return CameraSpec::from_json(arg).map_err(|e| anyhow::anyhow!("--camera: {e}"));
    }
    let path = Path::new(arg);
    let text = std::fs::read_to_string(path).with_context(|| {
        format!(
            "--camera is neither a preset (front, back, side, left, top, bottom, iso) nor a \
             readable JSON file: {}",
            path.display()
        )
    })?;
    CameraSpec::from_json(&text).map_err(|e| anyhow::anyhow!("{e}: {}", path.display()))
}

#[derive(Serialize)]
struct Report<'a> {
    output: &'a Path,
    width: u32,
    height: u32,
    adapter: String,
    camera: CameraSpec,
    legend: Option<&'a Legend>,
}

/// Runs `tosc render`.
pub fn run(g: &GlobalArgs, a: &RenderArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.point_size.is_finite() && a.point_size > 0.0,
        "--point-size must be positive, got {}",
        a.point_size
    );
    let spec = camera_spec(&a.camera)?;
    let geometries = a
        .files
        .iter()
        .map(|p| load(g, p))
        .collect::<anyhow::Result<Vec<Geometry>>>()?;
    let point_size = match a.point_metres {
        Some(m) if m.is_finite() && m > 0.0 => PointSize::Metres(m),
        Some(m) => anyhow::bail!("--point-metres must be positive, got {m}"),
        None => PointSize::Pixels(a.point_size),
    };
    let options = SceneOptions {
        color_by: a.color_by.clone(),
        style: Style {
            map: a.colormap,
            range: a.range,
            point_size,
            point_shading: if a.spheres {
                PointShading::Sphere
            } else {
                PointShading::Flat
            },
            shading: if a.flat {
                Shading::Flat
            } else {
                Shading::Smooth
            },
            opacity: a.opacity.clamp(0.0, 1.0),
            ..Style::default()
        },
        grid: a.grid,
        axes: a.axes,
    };
    let composed = compose(&geometries, &options)?;
    let bounds = composed
        .bounds
        .context("nothing to draw: every input is empty")?;
    let (width, height) = match (a.size, &spec) {
        (Some(s), _) => s,
        (None, CameraSpec::Pinhole(c)) => (c.intrinsics.width, c.intrinsics.height),
        (None, _) => (800, 600),
    };
    let camera = spec.resolve(&bounds, width, height);
    let has_cloud = geometries.iter().any(|g| matches!(g, Geometry::Cloud(_)));
    let edl = match a.edl {
        Some(s) if s > 0.0 => Some(Edl {
            strength: s,
            ..Edl::default()
        }),
        Some(_) => None,
        None => has_cloud.then(Edl::default),
    };
    let mut off = Offscreen::new()?;
    tracing::info!("rendering on {}", off.gpu.describe());
    for item in &composed.items {
        off.add(item);
    }
    let [r, gr, b] = a.background;
    let view = View {
        camera,
        background: [r, gr, b, 255],
        edl,
    };
    let mut image = off.render(&view)?;
    if !a.no_legend
        && let Some(l) = &composed.legend
    {
        draw_legend(&mut image, l);
    }
    image.write_png(&a.output)?;
    let used = CameraSpec::Pinhole(camera);
    if let Some(path) = &a.save_camera {
        atomic_write(path, |w| {
            serde_json::to_writer_pretty(&mut *w, &used).map_err(std::io::Error::other)?;
            w.write_all(b"\n")
        })?;
    }
    let report = Report {
        output: &a.output,
        width,
        height,
        adapter: off.gpu.describe(),
        camera: used,
        legend: composed.legend.as_ref(),
    };
    emit(g, &report, || {
        format!(
            "wrote {} ({width}x{height}, {} file(s), {})",
            a.output.display(),
            a.files.len(),
            report.adapter
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parses_sizes_ranges_cameras() {
        assert_eq!(parse_size("320x240"), Ok((320, 240)));
        assert!(parse_size("0x240").is_err());
        assert!(parse_size("320").is_err());
        assert_eq!(parse_range("-1,2.5"), Ok((-1.0, 2.5)));
        assert!(parse_range("2,1").is_err());
        assert_eq!(camera_spec("top").unwrap(), CameraSpec::Preset(Preset::Top));
        let CameraSpec::Orbit(o) = camera_spec(r#"{"orbit":{"distance":0.5}}"#).unwrap() else {
            panic!("expected an orbit camera")
        };
        assert_eq!(o.distance, 0.5);
        let err = camera_spec("/nonexistent/cam.json")
            .unwrap_err()
            .to_string();
        assert!(err.contains("preset") && err.contains("cam.json"), "{err}");
    }
}
