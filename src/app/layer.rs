//! One layer per loaded cloud or mesh: its geometry, how it is drawn, and (for clouds) its
//! selection. No GPU type here: the app uploads what [`Layer::item`] builds.

use std::path::PathBuf;

use serde::{Deserialize, Serialize};

use super::selection::{SELECTION_ATTRIBUTE, Selection};
use crate::cloud::io::Geometry;
use crate::cloud::{Attribute, Bounds};
use crate::render::color::{Channel, MASK_SELECTED};
use crate::render::{ColorBy, ColorMap, Item, Legend, PointSize, scene};

/// How a layer is coloured.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ColorMode {
    /// One colour.
    Solid([u8; 3]),
    /// The file's own colours.
    Rgb,
    /// A named attribute: labels get the categorical palette, masks selected/other,
    /// scalars viridis.
    Attribute(String),
}

impl ColorMode {
    /// The renderer's colouring.
    #[must_use]
    pub fn color_by(&self) -> ColorBy {
        match self {
            Self::Solid(c) => ColorBy::Solid(*c),
            Self::Rgb => ColorBy::Rgb,
            Self::Attribute(a) => ColorBy::Attribute(a.clone()),
        }
    }

    /// Short label for the layer panel.
    #[must_use]
    pub fn label(&self) -> String {
        match self {
            Self::Solid(_) => "solid".to_owned(),
            Self::Rgb => "file colours".to_owned(),
            Self::Attribute(a) => a.clone(),
        }
    }
}

/// A loaded cloud or mesh and how it is drawn.
#[derive(Debug, Clone, PartialEq)]
pub struct Layer {
    /// Display name (the file name).
    pub name: String,
    /// Where it came from, when it came from a file.
    pub path: Option<PathBuf>,
    /// The data.
    pub geometry: Geometry,
    /// Drawn or not.
    pub visible: bool,
    /// Colouring.
    pub color: ColorMode,
    /// Splat diameter, screen points (clouds).
    pub point_size: f32,
    /// The selection (clouds only).
    pub selection: Option<Selection>,
}

impl Layer {
    /// A layer for `geometry` named `name`, coloured by its part labels when it has them,
    /// else by its own colours (clouds) or solid (meshes, and clouds without colours);
    /// `index` picks the solid colour. A cloud's existing selection mask is kept.
    #[must_use]
    pub fn new(name: String, geometry: Geometry, index: usize, point_size: f32) -> Self {
        // Palette colour 1 (orange) is skipped: it is close to the selection colour.
        let k = if index == 0 { 0 } else { index + 1 };
        let solid = crate::render::color::label_color(k as u32);
        let color = match &geometry {
            Geometry::Cloud(c) if c.attributes.contains_key(crate::cloud::PART) => {
                ColorMode::Attribute(crate::cloud::PART.to_owned())
            }
            Geometry::Cloud(c) if c.colors.is_some() => ColorMode::Rgb,
            Geometry::Mesh(m) if m.face_parts.is_some() => {
                ColorMode::Attribute(crate::cloud::PART.to_owned())
            }
            Geometry::Mesh(_) => ColorMode::Solid(crate::render::color::MESH_DEFAULT),
            Geometry::Cloud(_) => ColorMode::Solid(solid),
        };
        let selection = match &geometry {
            Geometry::Cloud(c) => Some(match c.mask(SELECTION_ATTRIBUTE) {
                Some(m) if m.len() == c.len() => Selection::from_mask(m.to_vec()),
                _ => Selection::new(c.len()),
            }),
            Geometry::Mesh(_) => None,
        };
        Self {
            name,
            path: None,
            geometry,
            visible: true,
            color,
            point_size,
            selection,
        }
    }

    /// Positions of a cloud's points (none for a mesh).
    #[must_use]
    pub fn points(&self) -> Option<&[[f32; 3]]> {
        match &self.geometry {
            Geometry::Cloud(c) => Some(&c.positions),
            Geometry::Mesh(_) => None,
        }
    }

    /// Number of points (clouds) or vertices (meshes).
    #[must_use]
    pub fn point_count(&self) -> usize {
        match &self.geometry {
            Geometry::Cloud(c) => c.len(),
            Geometry::Mesh(m) => m.vertices.len(),
        }
    }

    /// Bounds of the geometry.
    #[must_use]
    pub fn bounds(&self) -> Option<Bounds> {
        self.geometry.bounds()
    }

    /// The colourings this layer offers: solid, file colours (clouds with colours), and
    /// every attribute (sorted by name; a mesh's face parts as `part`).
    #[must_use]
    pub fn color_modes(&self) -> Vec<ColorMode> {
        let mut out = vec![ColorMode::Solid(match &self.color {
            ColorMode::Solid(c) => *c,
            _ => crate::render::color::POINTS_DEFAULT,
        })];
        match &self.geometry {
            Geometry::Cloud(c) => {
                if c.colors.is_some() {
                    out.push(ColorMode::Rgb);
                }
                out.extend(c.attributes.keys().cloned().map(ColorMode::Attribute));
            }
            Geometry::Mesh(m) => {
                if m.face_parts.is_some() {
                    out.push(ColorMode::Attribute(crate::cloud::PART.to_owned()));
                }
            }
        }
        out
    }

    /// Writes the selection into the cloud's [`SELECTION_ATTRIBUTE`] mask (removing it
    /// when nothing is selected and the file had none), so saving the cloud saves it.
    pub fn store_selection(&mut self) {
        let (Geometry::Cloud(cloud), Some(sel)) = (&mut self.geometry, &self.selection) else {
            return;
        };
        if sel.count() == 0 && !cloud.attributes.contains_key(SELECTION_ATTRIBUTE) {
            return;
        }
        cloud.attributes.insert(
            SELECTION_ATTRIBUTE.to_owned(),
            Attribute::Mask(sel.mask().to_vec()),
        );
    }

    fn style(&self, pixels_per_point: f32) -> scene::Style {
        scene::Style {
            color_by: self.color.color_by(),
            map: ColorMap::Viridis,
            point_size: PointSize::Pixels(self.point_size * pixels_per_point),
            ..scene::Style::default()
        }
    }

    /// The drawable and its legend, with selected points in the selection colour (unless
    /// the layer is coloured by the selection mask itself, which shows it already).
    ///
    /// # Errors
    /// A message when the colouring reads an attribute the layer lacks.
    pub fn item(&self, pixels_per_point: f32) -> Result<(Item, Option<Legend>), String> {
        let style = self.style(pixels_per_point);
        let styled = match &self.geometry {
            Geometry::Cloud(c) => scene::points_item(c, &style),
            Geometry::Mesh(m) => scene::mesh_item(m, &style),
        }
        .map_err(|e| e.to_string())?;
        let mut item = styled.item;
        if let Item::Points(p) = &mut item {
            self.overlay_selection(&mut p.colors);
        }
        Ok((item, styled.legend))
    }

    /// Point colours only (after a selection edit or a colour change, to recolour without
    /// re-uploading positions). `None` for meshes.
    ///
    /// # Errors
    /// A message when the colouring reads an attribute the layer lacks.
    pub fn point_colors(&self) -> Result<Option<Vec<[u8; 4]>>, String> {
        let Geometry::Cloud(c) = &self.geometry else {
            return Ok(None);
        };
        let ch = Channel::of_points(c, &self.color.color_by()).map_err(|e| e.to_string())?;
        let range = ch.scalar_range().unwrap_or((0.0, 1.0));
        let mut colors = ch.colors(c.len(), ColorMap::Viridis, range);
        self.overlay_selection(&mut colors);
        Ok(Some(colors))
    }

    fn overlay_selection(&self, colors: &mut [[u8; 4]]) {
        if self.color == ColorMode::Attribute(SELECTION_ATTRIBUTE.to_owned()) {
            return;
        }
        let Some(sel) = &self.selection else { return };
        let s = MASK_SELECTED;
        for (c, &m) in colors.iter_mut().zip(sel.mask()) {
            if m {
                *c = [s[0], s[1], s[2], 255];
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::app::selection::Op;
    use crate::cloud::PointCloud;

    fn cloud_layer() -> Layer {
        let pts = (0..4).map(|i| [i as f32, 0.0, 0.0]).collect();
        Layer::new(
            "four".to_owned(),
            Geometry::Cloud(PointCloud::from_positions(pts)),
            0,
            3.0,
        )
    }

    #[test]
    fn selection_is_stored_as_a_mask_and_drawn_in_its_colour() {
        let mut layer = cloud_layer();
        layer.store_selection();
        let Geometry::Cloud(c) = &layer.geometry else {
            unreachable!()
        };
        assert!(c.mask(SELECTION_ATTRIBUTE).is_none(), "no empty mask added");
        layer.selection.as_mut().unwrap().apply(Op::Add, &[1, 3]);
        layer.store_selection();
        let Geometry::Cloud(c) = &layer.geometry else {
            unreachable!()
        };
        assert_eq!(
            c.mask(SELECTION_ATTRIBUTE).unwrap(),
            [false, true, false, true]
        );
        let colors = layer.point_colors().unwrap().unwrap();
        let s = MASK_SELECTED;
        assert_eq!(colors[1], [s[0], s[1], s[2], 255]);
        assert_ne!(colors[0], colors[1]);
        // Reloading keeps the mask as the selection.
        let again = Layer::new("again".to_owned(), layer.geometry.clone(), 1, 3.0);
        assert_eq!(again.selection.unwrap().count(), 2);
        assert!(
            layer
                .color_modes()
                .contains(&ColorMode::Attribute(SELECTION_ATTRIBUTE.to_owned()))
        );
    }

    #[test]
    fn unknown_attribute_is_an_error_not_a_panic() {
        let mut layer = cloud_layer();
        layer.color = ColorMode::Attribute("nope".to_owned());
        assert!(layer.point_colors().unwrap_err().contains("nope"));
        assert!(layer.item(1.0).is_err());
    }
}
