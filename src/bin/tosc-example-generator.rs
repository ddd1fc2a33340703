//! An example generator for the external command protocol (`docs/plugins.md`), used by the
//! tests to prove the protocol end to end: `tosc-example-generator [--mode M] JOB_DIR`.
//!
//! Mode `ok` (default) back-projects the job's depth PNG through its camera, mirrors the
//! seen surface through the plane across the viewing direction at the cloud's centroid (a
//! crude guess of the back), keeps a share 1 − λ of that guess per control scale, and writes
//! `shape_<i>.ply`, `image_<i>.png` (the depth as grey) and `result.json`. The other modes
//! misbehave on purpose: `hang` sleeps for an hour, `fail` exits with status 3, `garbage`
//! writes a `result.json` that is not JSON, `partial` lists only the first scale, `missing`
//! lists a shape file it never writes.
//!
//! Mode `regions` answers the regions stage's protocol (`regions::command`): it marks the
//! nearest third of the depth image's depth range (the side facing the camera) as the task
//! region and writes it as the image-space mask `input_mask.png`, which the inspector
//! projects onto the input. `regions-fail` exits with status 3.

use std::path::{Path, PathBuf};
use std::process::ExitCode;

use tosc::cloud::PointCloud;
use tosc::cloud::io::write_cloud;
use tosc::generate::ShapeFrame;
use tosc::generate::command::{Job, JobResult, RESULT_FORMAT, RESULT_VERSION, ResultCandidate};
use tosc::geom::camera::Camera;
use tosc::geom::depth::{backproject, read_depth};

fn main() -> ExitCode {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (mode, dir) = match args.as_slice() {
        [dir] => ("ok", dir),
        [flag, mode, dir] if flag == "--mode" => (mode.as_str(), dir),
        _ => {
            eprintln!(
                "usage: tosc-example-generator [--mode ok|hang|fail|garbage|partial|missing|regions|regions-fail] JOB_DIR"
            );
            return ExitCode::from(2);
        }
    };
    match run(mode, Path::new(dir)) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("tosc-example-generator: {e}");
            ExitCode::from(3)
        }
    }
}

fn run(mode: &str, dir: &Path) -> Result<(), String> {
    match mode {
        "hang" => {
            std::thread::sleep(std::time::Duration::from_hours(1));
            return Ok(());
        }
        "fail" | "regions-fail" => return Err(format!("failing on purpose (mode {mode})")),
        "regions" => return regions(dir),
        "garbage" => {
            return std::fs::write(dir.join("result.json"), b"this is not JSON {")
                .map_err(|e| e.to_string());
        }
        "ok" | "partial" | "missing" => {}
        other => return Err(format!("unknown mode {other:?}")),
    }
    let job_path = dir.join("job.json");
    let text = std::fs::read(&job_path).map_err(|e| format!("{}: {e}", job_path.display()))?;
    let job: Job =
        serde_json::from_slice(&text).map_err(|e| format!("{}: {e}", job_path.display()))?;
    let (depth, _) = read_depth(&dir.join(&job.header.depth_png)).map_err(|e| e.to_string())?;
    let camera = Camera {
        intrinsics: job.header.intrinsics,
        pose: job.header.pose,
    };
    let seen = backproject(&depth, &camera).map_err(|e| e.to_string())?;
    if seen.is_empty() {
        return Err("the depth image is empty".into());
    }
    let n = seen.len() as f32;
    let centroid: [f32; 3] =
        std::array::from_fn(|k| seen.positions.iter().map(|p| p[k]).sum::<f32>() / n);
    let f = camera.pose.forward().to_array();
    let mirrored: Vec<[f32; 3]> = seen
        .positions
        .iter()
        .map(|p| {
            let d: f32 = (0..3).map(|k| (p[k] - centroid[k]) * f[k]).sum();
            std::array::from_fn(|k| p[k] - 2.0 * d * f[k])
        })
        .collect();
    let mut candidates = Vec::new();
    for (i, &lambda) in job.scales.iter().enumerate() {
        // Keep every k-th mirrored point so that a share 1 − λ of the guess survives.
        let keep = ((1.0 - lambda).clamp(0.0, 1.0) * mirrored.len() as f32) as usize;
        let stride = if keep == 0 {
            usize::MAX
        } else {
            mirrored.len().div_ceil(keep)
        };
        let mut pts = seen.positions.clone();
        pts.extend(mirrored.iter().step_by(stride.max(1)).take(keep));
        let shape = format!("shape_{i}.ply");
        if !(mode == "missing" && i == 0) {
            write_cloud(&dir.join(&shape), &PointCloud::from_positions(pts))
                .map_err(|e| e.to_string())?;
        }
        let image = format!("image_{i}.png");
        write_grey(&dir.join(&image), &depth.depth, depth.width, depth.height)?;
        candidates.push(ResultCandidate {
            scale: lambda,
            shape,
            image: Some(image),
            frame: ShapeFrame::Input,
        });
    }
    if mode == "partial" {
        candidates.truncate(1);
    }
    let result = JobResult {
        format: RESULT_FORMAT.into(),
        version: RESULT_VERSION,
        candidates,
    };
    let bytes = serde_json::to_vec_pretty(&result).map_err(|e| e.to_string())?;
    std::fs::write(dir.join("result.json"), bytes).map_err(|e| e.to_string())
}

/// The depth as an 8-bit grey RGB PNG (near = bright).
fn write_grey(path: &PathBuf, depth: &[f32], w: u32, h: u32) -> Result<(), String> {
    let max = depth.iter().copied().fold(0.0f32, f32::max).max(1e-6);
    let data: Vec<u8> = depth
        .iter()
        .flat_map(|&d| {
            let v = if d > 0.0 {
                (255.0 * (1.0 - 0.8 * d / max)) as u8
            } else {
                0
            };
            [v, v, v]
        })
        .collect();
    let file = std::fs::File::create(path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w, h);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(|e| e.to_string())?;
    writer.write_image_data(&data).map_err(|e| e.to_string())
}

/// Mode `regions`: the nearest third of the depth range as `input_mask.png`.
fn regions(dir: &Path) -> Result<(), String> {
    use tosc::regions::command::{JOB_FORMAT, RegionsJob};
    let job_path = dir.join("job.json");
    let text = std::fs::read(&job_path).map_err(|e| format!("{}: {e}", job_path.display()))?;
    let job: RegionsJob =
        serde_json::from_slice(&text).map_err(|e| format!("{}: {e}", job_path.display()))?;
    if job.format != JOB_FORMAT {
        return Err(format!("{}: not a {JOB_FORMAT}", job_path.display()));
    }
    let (depth, _) = read_depth(&dir.join(&job.header.depth_png)).map_err(|e| e.to_string())?;
    let valid = depth.depth.iter().copied().filter(|&d| d > 0.0);
    let (lo, hi) = valid.fold((f32::INFINITY, 0.0_f32), |(lo, hi), d| {
        (lo.min(d), hi.max(d))
    });
    if !lo.is_finite() {
        return Err("the depth image is empty".into());
    }
    let cut = lo + (hi - lo) / 3.0;
    let data: Vec<u8> = depth
        .depth
        .iter()
        .map(|&d| if d > 0.0 && d <= cut { 255 } else { 0 })
        .collect();
    let path = dir.join("input_mask.png");
    let file = std::fs::File::create(&path).map_err(|e| format!("{}: {e}", path.display()))?;
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), depth.width, depth.height);
    enc.set_color(png::ColorType::Grayscale);
    enc.set_depth(png::BitDepth::Eight);
    let mut writer = enc.write_header().map_err(|e| e.to_string())?;
    writer.write_image_data(&data).map_err(|e| e.to_string())
}
