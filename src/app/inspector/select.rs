//! Selection and picking on the active layer through a camera.

use super::{InspectorApp, Picked};
use crate::app::log::Level;
use crate::app::scene::{Dirty, Streamed, VisibleCache};
use crate::app::selection::{self, Depth, Region};
use crate::cloud::Attribute;
use crate::cloud::io::Geometry;
use crate::geom::camera::Camera;

impl InspectorApp {
    pub(super) fn active_selection(&mut self) -> Option<&mut selection::Selection> {
        let i = self.scene.active?;
        self.scene.slots.get_mut(i)?.layer.selection.as_mut()
    }

    pub(super) fn edit_selection(&mut self, edit: impl FnOnce(&mut selection::Selection)) {
        let Some(i) = self.scene.active else { return };
        let Some(slot) = self.scene.slots.get_mut(i) else {
            return;
        };
        let Some(sel) = slot.layer.selection.as_mut() else {
            return;
        };
        edit(sel);
        slot.layer.store_selection();
        if slot.dirty == Dirty::Clean {
            slot.dirty = Dirty::Colors;
        }
        slot.streamed = slot.streamed.max(Streamed::Selection);
        let id = slot.id;
        self.pipeline.selection_edited(id, &self.state.pipeline);
    }

    fn depth_for(&self, i: usize) -> Depth {
        let px = self.scene.slots[i].layer.point_size * self.pixels_per_point;
        self.state.reach.depth(px)
    }

    /// Visibility of the active layer's points through `camera`, cached per stroke.
    fn visible_mask(&mut self, i: usize, camera: &Camera) -> Result<Vec<bool>, String> {
        let depth = self.depth_for(i);
        if let Some(c) = &self.scene.visible_cache
            && c.layer == i
            && c.camera == *camera
            && c.depth == depth
        {
            return Ok(c.mask.clone());
        }
        let Some(points) = self.scene.slots[i].layer.points() else {
            return Err("not a cloud".to_owned());
        };
        let mask = selection::visible(points, camera, depth).map_err(|e| e.to_string())?;
        self.scene.visible_cache = Some(VisibleCache {
            layer: i,
            camera: *camera,
            depth,
            mask: mask.clone(),
        });
        Ok(mask)
    }

    pub(super) fn select(&mut self, region: &Region, op: selection::Op, camera: &Camera) {
        let Some(i) = self.scene.active else { return };
        let Some(points) = self.scene.slots[i].layer.points() else {
            let name = self.scene.slots[i].layer.name.clone();
            self.note(
                Level::Warn,
                format!("{name} is a mesh: sample it into a cloud (layer panel) to select points"),
            );
            return;
        };
        let inside = match selection::select(points, camera, region, Depth::Through) {
            Ok(v) => v,
            Err(e) => {
                self.note(Level::Error, e.to_string());
                return;
            }
        };
        let chosen = if self.state.reach == crate::app::state::Reach::Through || inside.is_empty() {
            inside
        } else {
            match self.visible_mask(i, camera) {
                Ok(vis) => inside.into_iter().filter(|&k| vis[k]).collect(),
                Err(e) => {
                    self.note(Level::Error, format!("front-only selection failed: {e}"));
                    return;
                }
            }
        };
        self.edit_selection(|s| {
            s.apply(op, &chosen);
        });
    }

    pub(super) fn pick(&mut self, at: [f32; 2], camera: &Camera) {
        let Some(i) = self.scene.active else { return };
        let depth = self.depth_for(i);
        let layer = &self.scene.slots[i].layer;
        let Geometry::Cloud(cloud) = &layer.geometry else {
            self.picked = None;
            return;
        };
        let max_px =
            (6.0 * self.pixels_per_point).max(0.5 * layer.point_size * self.pixels_per_point);
        match selection::pick(&cloud.positions, camera, at, max_px, depth) {
            Ok(Some(index)) => {
                let attributes = cloud
                    .attributes
                    .iter()
                    .filter_map(|(name, a)| Some((name.clone(), attribute_value(a, index)?)))
                    .collect();
                self.picked = Some(Picked {
                    layer: layer.name.clone(),
                    index,
                    position: cloud.positions[index],
                    attributes,
                });
            }
            Ok(None) => self.picked = None,
            Err(e) => self.note(Level::Error, e.to_string()),
        }
    }
}

fn attribute_value(a: &Attribute, i: usize) -> Option<String> {
    Some(match a {
        Attribute::Scalar(v) => format!("{:.4}", v.get(i)?),
        Attribute::Label { values, names } => {
            let v = *values.get(i)?;
            match names.get(v as usize).filter(|n| !n.is_empty()) {
                Some(n) => format!("{v} ({n})"),
                None => v.to_string(),
            }
        }
        Attribute::Mask(m) => m.get(i)?.to_string(),
    })
}
