//! What can be drawn, as plain CPU data: point splats, triangle meshes, thick lines; and
//! builders for them from clouds, meshes, frames, axes and a ground grid.
//!
//! Items are uploaded once ([`super::Renderer::add`]); colours can be replaced without
//! re-uploading positions.

use glam::{Mat3, Vec3};

use super::RenderError;
use super::color::{Channel, ColorBy, ColorMap, Legend, MeshElement};
use crate::cloud::{Bounds, PointCloud, TriMesh};
use crate::geom::camera::Pose;

/// Diameter of a point splat.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PointSize {
    /// On screen, pixels: every point equally visible whatever its depth.
    Pixels(f32),
    /// In the world, metres: splats shrink with distance and close into a surface.
    Metres(f32),
}

/// How a splat is shaded.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum PointShading {
    /// Its colour as it is (pair with eye-dome lighting to see the shape).
    #[default]
    Flat,
    /// Lit as a small sphere facing the camera.
    Sphere,
}

/// Point splats: camera-facing discs, one per point.
#[derive(Debug, Clone, PartialEq)]
pub struct Points {
    /// Positions, metres.
    pub positions: Vec<[f32; 3]>,
    /// sRGBA per point (same length as `positions`).
    pub colors: Vec<[u8; 4]>,
    /// Splat diameter.
    pub size: PointSize,
    /// Shading.
    pub shading: PointShading,
}

/// Mesh normals for lighting.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Shading {
    /// Interpolated vertex normals.
    #[default]
    Smooth,
    /// One normal per face (from screen-space derivatives, so no vertex is duplicated
    /// for it).
    Flat,
}

/// Colours of a mesh.
#[derive(Debug, Clone, PartialEq)]
pub enum MeshColors {
    /// One sRGBA colour.
    Uniform([u8; 4]),
    /// sRGBA per vertex.
    PerVertex(Vec<[u8; 4]>),
    /// sRGBA per face (part labels).
    PerFace(Vec<[u8; 4]>),
}

/// A lit triangle mesh, opaque or (for overlays) translucent.
#[derive(Debug, Clone, PartialEq)]
pub struct Mesh {
    /// Vertex positions, metres.
    pub vertices: Vec<[f32; 3]>,
    /// Triangles (any winding: both sides are lit).
    pub faces: Vec<[u32; 3]>,
    /// Unit vertex normals; computed (area-weighted) when absent.
    pub normals: Option<Vec<[f32; 3]>>,
    /// Colours.
    pub colors: MeshColors,
    /// Smooth or flat.
    pub shading: Shading,
    /// 1 = opaque; below, blended over what is behind (drawn after opaque items, in
    /// order, without writing depth).
    pub opacity: f32,
}

/// Screen-space thick line segments (frames, correspondences, hand skeletons, grids).
#[derive(Debug, Clone, PartialEq)]
pub struct Lines {
    /// Segment end points, metres.
    pub segments: Vec<[[f32; 3]; 2]>,
    /// sRGBA per segment.
    pub colors: Vec<[u8; 4]>,
    /// Width, pixels.
    pub width_px: f32,
}

/// One drawable.
#[derive(Debug, Clone, PartialEq)]
pub enum Item {
    /// Point splats.
    Points(Points),
    /// A triangle mesh.
    Mesh(Mesh),
    /// Line segments.
    Lines(Lines),
}

impl Item {
    /// Bounds of what the item draws (`None` when empty).
    #[must_use]
    pub fn bounds(&self) -> Option<Bounds> {
        match self {
            Self::Points(p) => Bounds::of(&p.positions),
            Self::Mesh(m) => Bounds::of(&m.vertices),
            Self::Lines(l) => {
                let pts: Vec<[f32; 3]> = l.segments.iter().flatten().copied().collect();
                Bounds::of(&pts)
            }
        }
    }
}

/// Union of optional bounds.
#[must_use]
pub fn union(a: Option<Bounds>, b: Option<Bounds>) -> Option<Bounds> {
    match (a, b) {
        (Some(a), Some(b)) => Some(Bounds {
            min: std::array::from_fn(|k| a.min[k].min(b.min[k])),
            max: std::array::from_fn(|k| a.max[k].max(b.max[k])),
        }),
        (a, None) => a,
        (None, b) => b,
    }
}

/// How clouds and meshes become items.
#[derive(Debug, Clone, PartialEq)]
pub struct Style {
    /// What colours elements.
    pub color_by: ColorBy,
    /// Map for scalars.
    pub map: ColorMap,
    /// Scalar range; `None` uses the data's own min and max.
    pub range: Option<(f32, f32)>,
    /// Splat size.
    pub point_size: PointSize,
    /// Splat shading.
    pub point_shading: PointShading,
    /// Mesh shading.
    pub shading: Shading,
    /// Mesh opacity.
    pub opacity: f32,
}

impl Default for Style {
    fn default() -> Self {
        Self {
            color_by: ColorBy::Solid(super::color::POINTS_DEFAULT),
            map: ColorMap::Viridis,
            range: None,
            point_size: PointSize::Pixels(3.0),
            point_shading: PointShading::Flat,
            shading: Shading::Smooth,
            opacity: 1.0,
        }
    }
}

/// An item and the legend of its colours.
#[derive(Debug, Clone, PartialEq)]
pub struct Styled {
    /// The drawable.
    pub item: Item,
    /// What its colours mean, when they mean something.
    pub legend: Option<Legend>,
}

/// Splats of `cloud` coloured as `style` says.
///
/// # Errors
/// [`RenderError::Attribute`] when the colouring reads something the cloud lacks.
pub fn points_item(cloud: &PointCloud, style: &Style) -> Result<Styled, RenderError> {
    let ch = Channel::of_points(cloud, &style.color_by)?;
    let range = style
        .range
        .or_else(|| ch.scalar_range())
        .unwrap_or((0.0, 1.0));
    Ok(Styled {
        item: Item::Points(Points {
            positions: cloud.positions.clone(),
            colors: ch.colors(cloud.len(), style.map, range),
            size: style.point_size,
            shading: style.point_shading,
        }),
        legend: ch.legend(style.map, range),
    })
}

/// `mesh` lit and coloured as `style` says (an uncoloured mesh is
/// [`MESH_DEFAULT`](super::color::MESH_DEFAULT) unless the style asks for a solid colour).
///
/// # Errors
/// [`RenderError::Attribute`] when the colouring reads something the mesh lacks.
pub fn mesh_item(mesh: &TriMesh, style: &Style) -> Result<Styled, RenderError> {
    let (ch, element) = Channel::of_mesh(mesh, &style.color_by)?;
    let range = style
        .range
        .or_else(|| ch.scalar_range())
        .unwrap_or((0.0, 1.0));
    let alpha = (style.opacity.clamp(0.0, 1.0) * 255.0).round() as u8;
    let with_alpha = |mut v: Vec<[u8; 4]>| {
        for c in &mut v {
            c[3] = alpha;
        }
        v
    };
    let colors = match (&ch, element) {
        (Channel::Solid(c), _) => MeshColors::Uniform([c[0], c[1], c[2], alpha]),
        (_, MeshElement::Vertex) => {
            MeshColors::PerVertex(with_alpha(ch.colors(mesh.vertices.len(), style.map, range)))
        }
        (_, MeshElement::Face) => {
            MeshColors::PerFace(with_alpha(ch.colors(mesh.faces.len(), style.map, range)))
        }
    };
    Ok(Styled {
        item: Item::Mesh(Mesh {
            vertices: mesh.vertices.clone(),
            faces: mesh.faces.clone(),
            normals: mesh.normals.clone(),
            colors,
            shading: style.shading,
            opacity: style.opacity.clamp(0.0, 1.0),
        }),
        legend: ch.legend(style.map, range),
    })
}

/// Colours of the three axes: x red, y green, z blue (the usual convention).
pub const AXIS_COLORS: [[u8; 4]; 3] = [[220, 50, 47, 255], [60, 170, 60, 255], [40, 100, 220, 255]];

/// The x, y, z axes of `pose` (camera or hand frame), `length` metres long.
#[must_use]
pub fn frame(pose: &Pose, length: f32, width_px: f32) -> Lines {
    let r = pose.rotation_matrix();
    frame_at(Vec3::from(pose.position), r, length, width_px)
}

/// The world axes at `origin`.
#[must_use]
pub fn axes(origin: [f32; 3], length: f32, width_px: f32) -> Lines {
    frame_at(Vec3::from(origin), Mat3::IDENTITY, length, width_px)
}

fn frame_at(o: Vec3, r: Mat3, length: f32, width_px: f32) -> Lines {
    let ends = [r.x_axis, r.y_axis, r.z_axis].map(|a| (o + a * length).to_array());
    Lines {
        segments: ends.iter().map(|&e| [o.to_array(), e]).collect(),
        colors: AXIS_COLORS.to_vec(),
        width_px,
    }
}

/// Segments between paired points (correspondences), one colour.
///
/// # Errors
/// [`RenderError::Attribute`] when the two lists differ in length.
pub fn correspondences(
    from: &[[f32; 3]],
    to: &[[f32; 3]],
    color: [u8; 4],
    width_px: f32,
) -> Result<Lines, RenderError> {
    if from.len() != to.len() {
        return Err(RenderError::Attribute {
            name: "correspondences".to_owned(),
            detail: format!("{} start points but {} end points", from.len(), to.len()),
        });
    }
    Ok(Lines {
        segments: from.iter().zip(to).map(|(&a, &b)| [a, b]).collect(),
        colors: vec![color; from.len()],
        width_px,
    })
}

/// A skeleton: bones as index pairs into `joints` (out-of-range bones are skipped).
#[must_use]
pub fn skeleton(joints: &[[f32; 3]], bones: &[[usize; 2]], color: [u8; 4], width_px: f32) -> Lines {
    let segments: Vec<[[f32; 3]; 2]> = bones
        .iter()
        .filter_map(|&[a, b]| Some([*joints.get(a)?, *joints.get(b)?]))
        .collect();
    Lines {
        colors: vec![color; segments.len()],
        segments,
        width_px,
    }
}

/// The largest of 1, 2, 5 × 10^k not above `x` (grid spacing).
fn nice_step(x: f32) -> f32 {
    let e = x.max(1e-6).log10().floor();
    let base = 10f32.powf(e);
    let m = x / base;
    base * if m >= 5.0 {
        5.0
    } else if m >= 2.0 {
        2.0
    } else {
        1.0
    }
}

/// Grey colour of grid lines.
pub const GRID_COLOR: [u8; 4] = [175, 175, 175, 255];

/// A ground grid under `bounds` (in the plane y = min y, world up +y), covering its x–z
/// footprint plus a margin, with a round spacing (1, 2 or 5 × 10^k m) of about a tenth
/// of the scene.
#[must_use]
pub fn ground_grid(bounds: &Bounds) -> Lines {
    let size = bounds.extent()[0].max(bounds.extent()[2]).max(1e-3);
    let step = nice_step(size / 6.0);
    let c = bounds.center();
    let half = (0.75 * size / step).ceil() * step;
    let (x0, z0) = ((c[0] / step).round() * step, (c[2] / step).round() * step);
    let y = bounds.min[1];
    let n = (2.0 * half / step).round() as i32;
    let mut segments = Vec::with_capacity(2 * (n as usize + 1));
    for i in 0..=n {
        let t = -half + i as f32 * step;
        segments.push([[x0 + t, y, z0 - half], [x0 + t, y, z0 + half]]);
        segments.push([[x0 - half, y, z0 + t], [x0 + half, y, z0 + t]]);
    }
    Lines {
        colors: vec![GRID_COLOR; segments.len()],
        segments,
        width_px: 1.0,
    }
}

/// How several files become one scene.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct SceneOptions {
    /// Colouring; `None` gives each file its own palette colour (meshes a neutral grey
    /// when alone).
    pub color_by: Option<ColorBy>,
    /// Everything else about the look (its `color_by` is ignored).
    pub style: Style,
    /// Draw a ground grid under the scene.
    pub grid: bool,
    /// Draw the world axes at the origin.
    pub axes: bool,
}

/// A scene built from files.
#[derive(Debug, Clone, PartialEq)]
pub struct Composed {
    /// Items in draw order (grid and axes first).
    pub items: Vec<Item>,
    /// The legend of the colouring, when it means something (one for the whole scene:
    /// scalars share one range; label legends list every class seen).
    pub legend: Option<Legend>,
    /// Bounds of the geometry (not of the grid), `None` when all inputs are empty.
    pub bounds: Option<Bounds>,
}

/// Items for `geometries` (clouds and meshes) as `options` says. Scalars are mapped with
/// one range over all inputs (the style's, or the data's min and max), so colours compare
/// across files.
///
/// # Errors
/// [`RenderError::Attribute`] when an input lacks what the colouring reads.
pub fn compose(
    geometries: &[crate::cloud::io::Geometry],
    options: &SceneOptions,
) -> Result<Composed, RenderError> {
    use crate::cloud::io::Geometry;
    let several = geometries.len() > 1;
    let color_for = |i: usize, g: &Geometry| match &options.color_by {
        Some(c) => c.clone(),
        None if several => ColorBy::Solid(super::color::label_color(i as u32)),
        None => match g {
            Geometry::Cloud(_) => ColorBy::Rgb,
            Geometry::Mesh(_) => ColorBy::Solid(super::color::MESH_DEFAULT),
        },
    };
    let mut range = options.style.range;
    if range.is_none() {
        for (i, g) in geometries.iter().enumerate() {
            let by = color_for(i, g);
            let ch = match g {
                Geometry::Cloud(c) => Channel::of_points(c, &by)?,
                Geometry::Mesh(m) => Channel::of_mesh(m, &by)?.0,
            };
            if let Some((lo, hi)) = ch.scalar_range() {
                range = Some(range.map_or((lo, hi), |(a, b): (f32, f32)| (a.min(lo), b.max(hi))));
            }
        }
    }
    let mut bounds = None;
    let mut items = Vec::new();
    let mut legend: Option<Legend> = None;
    for (i, g) in geometries.iter().enumerate() {
        let style = Style {
            color_by: color_for(i, g),
            range,
            ..options.style.clone()
        };
        let styled = match g {
            Geometry::Cloud(c) => points_item(c, &style)?,
            Geometry::Mesh(m) => mesh_item(m, &style)?,
        };
        bounds = union(bounds, g.bounds());
        legend = merge_legends(legend, styled.legend);
        items.push(styled.item);
    }
    let mut helpers = Vec::new();
    if let Some(b) = &bounds {
        if options.grid {
            helpers.push(Item::Lines(ground_grid(b)));
        }
        if options.axes {
            let e = b.extent();
            let len = 0.3 * e[0].max(e[1]).max(e[2]).max(1e-3);
            helpers.push(Item::Lines(axes([0.0; 3], len, 2.0)));
        }
    }
    helpers.extend(items);
    Ok(Composed {
        items: helpers,
        legend,
        bounds,
    })
}

fn merge_legends(a: Option<Legend>, b: Option<Legend>) -> Option<Legend> {
    match (a, b) {
        (Some(Legend::Labels(mut x)), Some(Legend::Labels(y))) => {
            x.extend(y);
            x.sort_by_key(|e| e.value);
            x.dedup_by_key(|e| e.value);
            Some(Legend::Labels(x))
        }
        (Some(a), _) => Some(a),
        (None, b) => b,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn grid_and_steps() {
        for (x, step) in [(0.033, 0.02), (0.07, 0.05), (0.012, 0.01), (3.0, 2.0)] {
            assert!((nice_step(x) - step).abs() < 1e-6, "{x}: {}", nice_step(x));
        }
        let b = Bounds {
            min: [-0.1, 0.0, -0.05],
            max: [0.1, 0.3, 0.05],
        };
        let g = ground_grid(&b);
        assert!(g.segments.iter().flatten().all(|p| p[1] == 0.0));
        let gb = Item::Lines(g).bounds().unwrap();
        assert!(gb.min[0] <= -0.1 && gb.max[0] >= 0.1);
    }

    #[test]
    fn normals_of_a_tetrahedron_point_out() {
        let mesh = TriMesh {
            vertices: vec![
                [0.0, 0.0, 0.0],
                [1.0, 0.0, 0.0],
                [0.0, 1.0, 0.0],
                [0.0, 0.0, 1.0],
            ],
            faces: vec![[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]],
            ..TriMesh::default()
        };
        let n = mesh.vertex_normals();
        let centre = Vec3::splat(0.25);
        for (p, n) in mesh.vertices.iter().zip(&n) {
            assert!((Vec3::from(*p) - centre).dot(Vec3::from(*n)) > 0.0);
        }
    }
}
