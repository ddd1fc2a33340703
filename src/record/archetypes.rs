//! Our types as Rerun archetypes: clouds, meshes, cameras, depth images.
//!
//! Colours come from `render::color` (the renderer's colour-by-attribute rules), so a
//! recording and a render of the same data look the same.

use rerun::components::ViewCoordinates;
use rerun::datatypes::ChannelDatatype;

use super::RecordError;
use crate::cloud::{PointCloud, TriMesh};
use crate::geom::camera::{Camera, Intrinsics};
use crate::geom::depth::DepthImage;
use crate::render::color::{Channel, ColorBy, ColorMap, MeshElement};

/// How a cloud is drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct CloudStyle {
    /// What decides each point's colour.
    pub color_by: ColorBy,
    /// The colour map of scalar attributes.
    pub color_map: ColorMap,
    /// Point radius in metres; `None` picks one from the cloud's size and point count.
    pub radius: Option<f32>,
}

impl CloudStyle {
    /// Colours by `color_by`, viridis for scalars, automatic radius.
    #[must_use]
    pub fn new(color_by: ColorBy) -> Self {
        Self {
            color_by,
            color_map: ColorMap::default(),
            radius: None,
        }
    }
}

/// Part labels when the cloud has a `part` attribute (scanner output, sampled part
/// meshes), else the file's colours (or the default point colour).
#[must_use]
pub fn color_by_parts(cloud: &PointCloud) -> ColorBy {
    if cloud.attributes.contains_key(crate::cloud::PART) {
        ColorBy::Attribute(crate::cloud::PART.to_owned())
    } else {
        ColorBy::Rgb
    }
}

/// A radius that makes a cloud read as a surface without blobs: `diagonal / (4 √n)`, a
/// third of the spacing of `n` points on a flat square of that diagonal (spacing =
/// side / √n), somewhat more on a curved object, whose area per diagonal² is larger.
fn auto_radius(cloud: &PointCloud) -> f32 {
    let n = cloud.len().max(1) as f32;
    let diag = cloud.bounds().map_or(1.0, |b| {
        let e = b.extent();
        (e[0] * e[0] + e[1] * e[1] + e[2] * e[2]).sqrt()
    });
    (0.25 * diag / n.sqrt()).max(1e-5)
}

fn srgba(c: [u8; 4]) -> rerun::Color {
    rerun::Color::from_unmultiplied_rgba(c[0], c[1], c[2], c[3])
}

/// The colours `by` gives `n` elements through `channel`.
fn channel_colors(channel: &Channel, n: usize, map: ColorMap) -> Vec<rerun::Color> {
    let range = channel.scalar_range().unwrap_or((0.0, 1.0));
    channel
        .colors(n, map, range)
        .into_iter()
        .map(srgba)
        .collect()
}

/// `Points3D` of a cloud.
///
/// # Errors
/// [`RecordError::Color`] when the style reads an attribute the cloud lacks.
pub(super) fn points(
    cloud: &PointCloud,
    style: &CloudStyle,
) -> Result<rerun::Points3D, RecordError> {
    let channel = Channel::of_points(cloud, &style.color_by)?;
    let colors = channel_colors(&channel, cloud.len(), style.color_map);
    let radius = style.radius.unwrap_or_else(|| auto_radius(cloud));
    Ok(rerun::Points3D::new(cloud.positions.iter().copied())
        .with_colors(colors)
        .with_radii([radius]))
}

/// `Mesh3D` of a mesh, with vertex normals (the file's, else area-weighted) and colours.
/// A per-face colouring (part labels) gives every face its own three vertices, since
/// `Mesh3D` colours vertices only.
///
/// # Errors
/// [`RecordError::InvalidMesh`] for a face index past the vertices or normals of another
/// length; [`RecordError::Color`] when `by` reads what the mesh lacks.
pub(super) fn mesh(m: &TriMesh, by: &ColorBy) -> Result<rerun::Mesh3D, RecordError> {
    let n = m.vertices.len();
    if let Some(bad) = m.faces.iter().flatten().find(|&&i| i as usize >= n) {
        return Err(RecordError::InvalidMesh(format!(
            "face index {bad} is past the {n} vertices"
        )));
    }
    let normals = match &m.normals {
        Some(v) if v.len() == n => v.clone(),
        Some(v) => {
            return Err(RecordError::InvalidMesh(format!(
                "{} normals for {n} vertices",
                v.len()
            )));
        }
        None => m.vertex_normals(),
    };
    let (channel, element) = Channel::of_mesh(m, by)?;
    Ok(match element {
        MeshElement::Vertex => {
            let colors = channel_colors(&channel, n, ColorMap::default());
            rerun::Mesh3D::new(m.vertices.iter().copied())
                .with_triangle_indices(m.faces.iter().copied())
                .with_vertex_normals(normals)
                .with_vertex_colors(colors)
        }
        MeshElement::Face => {
            let face_colors = channel_colors(&channel, m.faces.len(), ColorMap::default());
            // Indices were checked above.
            let corner = |i: u32| i as usize;
            let positions = m
                .faces
                .iter()
                .flat_map(|f| f.map(|i| m.vertices[corner(i)]));
            let corner_normals: Vec<[f32; 3]> = m
                .faces
                .iter()
                .flat_map(|f| f.map(|i| normals[corner(i)]))
                .collect();
            let colors = face_colors.iter().flat_map(|&c| [c, c, c]);
            let indices = (0..m.faces.len() as u32).map(|f| [3 * f, 3 * f + 1, 3 * f + 2]);
            rerun::Mesh3D::new(positions)
                .with_triangle_indices(indices)
                .with_vertex_normals(corner_normals)
                .with_vertex_colors(colors)
        }
    })
}

/// The camera's pose as the transform from its frame to the object frame (Rerun's
/// parent-from-child default): `world = R · camera + position`.
pub(super) fn camera_transform(camera: &Camera) -> rerun::Transform3D {
    // `Pose::rotation` holds columns, as `Mat3x3::from([[f32; 3]; 3])` reads them.
    rerun::Transform3D::from_translation_mat3x3(camera.pose.position, camera.pose.rotation)
}

/// The pinhole of `intrinsics`. Our cameras follow `OpenCV` (x right, y down, z forward),
/// which is Rerun's RDF; stated explicitly so a change of Rerun's default cannot flip it.
pub(super) fn pinhole(k: &Intrinsics) -> rerun::Pinhole {
    // Column-major image-from-camera matrix; principal point in pixels with pixel centres at
    // +½ in both conventions.
    rerun::Pinhole::new([[k.fx, 0.0, 0.0], [0.0, k.fy, 0.0], [k.cx, k.cy, 1.0]])
        .with_resolution([k.width as f32, k.height as f32])
        .with_camera_xyz(ViewCoordinates::RDF)
}

/// A depth image in metres (0 = no data, as Rerun reads it).
///
/// # Errors
/// [`RecordError::InvalidImage`] when the pixel count is not width × height.
pub(super) fn depth(d: &DepthImage) -> Result<rerun::DepthImage, RecordError> {
    let expected = d.width as usize * d.height as usize;
    if d.depth.len() != expected {
        return Err(RecordError::InvalidImage(format!(
            "{} depth values for {}x{} pixels",
            d.depth.len(),
            d.width,
            d.height
        )));
    }
    let bytes: Vec<u8> = bytemuck::cast_slice(&d.depth).to_vec();
    Ok(rerun::DepthImage::from_data_type_and_bytes(
        bytes,
        [d.width, d.height],
        ChannelDatatype::F32,
    )
    .with_meter(1.0))
}

/// An 8-bit RGB or RGBA image (`channels` 3 or 4), rows top to bottom.
///
/// # Errors
/// [`RecordError::InvalidImage`] when the byte count is not width × height × channels.
pub(super) fn image(
    width: u32,
    height: u32,
    channels: u8,
    pixels: &[u8],
) -> Result<rerun::Image, RecordError> {
    let expected = width as usize * height as usize * usize::from(channels);
    if pixels.len() != expected || !(channels == 3 || channels == 4) {
        return Err(RecordError::InvalidImage(format!(
            "{} bytes for {width}x{height} pixels of {channels} channels (3 or 4)",
            pixels.len()
        )));
    }
    Ok(if channels == 3 {
        rerun::Image::from_rgb24(pixels.to_vec(), [width, height])
    } else {
        rerun::Image::from_rgba32(pixels.to_vec(), [width, height])
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::shapes::{Category, generate};

    #[test]
    fn auto_radius_scales_with_size_and_density() {
        // A 50 × 50 grid on a 1 m square: spacing 1/49 m.
        let c = PointCloud {
            positions: (0..2500)
                .map(|i| [(i % 50) as f32 / 49.0, (i / 50) as f32 / 49.0, 0.0])
                .collect(),
            ..PointCloud::default()
        };
        let r = auto_radius(&c);
        let ratio = r * 49.0;
        assert!((0.3..0.4).contains(&ratio), "radius / spacing = {ratio}");
        let mut bigger = c.clone();
        bigger
            .positions
            .iter_mut()
            .for_each(|p| *p = p.map(|x| x * 10.0));
        assert!((auto_radius(&bigger) / r - 10.0).abs() < 1e-3);
    }

    #[test]
    fn mesh_checks_indices_and_colours_parts_per_face() {
        let mug = generate(Category::Mug, 0).mesh;
        assert!(mug.face_parts.is_some());
        assert!(mesh(&mug, &ColorBy::Attribute("part".to_owned())).is_ok());
        assert!(mesh(&mug, &ColorBy::Attribute("nope".to_owned())).is_err());
        let mut bad = mug.clone();
        bad.faces[0][1] = u32::MAX;
        assert!(matches!(
            mesh(&bad, &ColorBy::Normal),
            Err(RecordError::InvalidMesh(_))
        ));
    }

    #[test]
    fn images_check_their_size() {
        let d = DepthImage {
            width: 4,
            height: 3,
            depth: vec![0.5; 11],
            face: None,
        };
        assert!(matches!(depth(&d), Err(RecordError::InvalidImage(_))));
        assert!(image(2, 2, 3, &[0; 12]).is_ok());
        assert!(image(2, 2, 4, &[0; 12]).is_err());
        assert!(image(2, 2, 2, &[0; 8]).is_err());
    }
}
