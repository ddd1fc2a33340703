//! Procedural objects (watertight labelled parts, sizes, seeds), the task lexicon, and the
//! virtual scanner (reproducibility, visibility, noise, occlusion, labels).

use std::path::{Path, PathBuf};

use glam::Vec3;
use tosc::cloud::TriMesh;
use tosc::geom::camera::{Camera, Intrinsics};
use tosc::geom::depth::render_mesh;
use tosc::shapes::{Category, generate};

/// Writes a PNG per category (three views, parts coloured, Lambert-shaded) into
/// /tmp/tosc_shapes, to look at: `cargo test --test shapes_scanner -- --ignored previews`.
#[test]
#[ignore = "writes preview images for a visual check"]
fn previews() {
    let dir = Path::new("/tmp/tosc_shapes");
    std::fs::create_dir_all(dir).unwrap();
    for c in Category::ALL {
        for seed in [0, 1] {
            let mesh = generate(c, seed).mesh;
            let img = preview(
                &mesh,
                &[
                    [0.35, 0.4, 1.0],
                    [1.0, 0.25, 0.15],
                    [0.15, 1.0, 0.35],
                    [-1.0, 0.3, -0.4],
                ],
            );
            save_rgb(&dir.join(format!("{c}_{seed}.png")), 4 * 300, 300, &img);
        }
    }
    let can = tosc::cloud::io::read_mesh(&object("robosuite_can.stl")).unwrap();
    let img = preview(
        &can,
        &[
            [0.35, 0.4, 1.0],
            [1.0, 0.25, 0.15],
            [0.15, 1.0, 0.35],
            [-1.0, 0.3, -0.4],
        ],
    );
    save_rgb(&dir.join("robosuite_can.png"), 4 * 300, 300, &img);
}

fn object(name: &str) -> PathBuf {
    let shared = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data/objects")
        .join(name);
    if shared.exists() {
        shared
    } else {
        Path::new(env!("CARGO_MANIFEST_DIR"))
            .join("assets/objects")
            .join(name)
    }
}

const PALETTE: [[f32; 3]; 6] = [
    [0.85, 0.85, 0.85],
    [0.9, 0.45, 0.2],
    [0.25, 0.55, 0.9],
    [0.3, 0.75, 0.35],
    [0.85, 0.3, 0.6],
    [0.9, 0.8, 0.2],
];

/// Views side by side, 300×300 each, camera framed on the object.
fn preview(mesh: &TriMesh, dirs: &[[f32; 3]]) -> Vec<u8> {
    let b = mesh.bounds().unwrap();
    let centre = Vec3::from(b.center());
    let dist = 1.3 * b.diagonal();
    let intr = Intrinsics::centered(300, 300, 300.0);
    let width = 300 * dirs.len();
    let mut img = vec![255u8; width * 300 * 3];
    for (k, d) in dirs.iter().enumerate() {
        let eye = centre + dist * Vec3::from(*d).normalize();
        let cam = Camera::looking_at(intr, eye.to_array(), centre.to_array());
        let depth = render_mesh(mesh, &cam).unwrap();
        let faces = depth.face.as_ref().unwrap();
        for y in 0..300u32 {
            for x in 0..300u32 {
                let i = (y * 300 + x) as usize;
                if depth.depth[i] <= 0.0 || faces[i] == u32::MAX {
                    continue;
                }
                let f = mesh.faces[faces[i] as usize];
                let [a, bb, c] = f.map(|v| Vec3::from(mesh.vertices[v as usize]));
                let n = (bb - a).cross(c - a).normalize_or_zero();
                let r = cam.pixel_ray(x, y);
                // Front faces light, back faces (inside views) darker and bluish.
                let front = n.dot(r) < 0.0;
                let shade = 0.25 + 0.75 * n.dot(r).abs();
                let part = mesh
                    .face_parts
                    .as_ref()
                    .map_or(0, |p| p[faces[i] as usize] as usize);
                let col = if front {
                    PALETTE[part % PALETTE.len()]
                } else {
                    [0.2, 0.2, 0.5]
                };
                let o = ((y as usize) * width + k * 300 + x as usize) * 3;
                for ch in 0..3 {
                    img[o + ch] = (255.0 * shade * col[ch]).clamp(0.0, 255.0) as u8;
                }
            }
        }
    }
    img
}

fn save_rgb(path: &Path, w: usize, h: usize, rgb: &[u8]) {
    let file = std::fs::File::create(path).unwrap();
    let mut enc = png::Encoder::new(std::io::BufWriter::new(file), w as u32, h as u32);
    enc.set_color(png::ColorType::Rgb);
    enc.set_depth(png::BitDepth::Eight);
    enc.write_header().unwrap().write_image_data(rgb).unwrap();
}
