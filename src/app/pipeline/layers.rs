//! Stage results as layers: the input with its task mask, the HPR-visible points and the
//! viewpoint's frustum, the selected candidate at the shown stage (and a second one in
//! the second 3D view), the restored shape.

use std::sync::Arc;

use super::run::shows_candidates;
use super::{DISTANCE_ATTRIBUTE, PipelinePanel, RESIDUAL_ATTRIBUTE, TASK_ATTRIBUTE, names};
use crate::app::host::Host;
use crate::app::layer::ColorMode;
use crate::app::scene::ViewId;
use crate::cloud::{Attribute, PointCloud};
use crate::geom::camera::Camera;
use crate::geom::kdtree::KdTree;
use crate::pipeline::{Stage, StageResult, view};
use crate::record::stages::candidate_color;
use crate::render::color::{MASK_OTHER, MASK_SELECTED};
use crate::render::scene::Lines;

/// Nearest-neighbour distances from `points` to `to`, metres (zeros when `to` is empty).
fn distances(points: &[[f32; 3]], to: &[[f32; 3]]) -> Vec<f32> {
    KdTree::new(to).nearest_all(points).map_or_else(
        || vec![0.0; points.len()],
        |nb| nb.iter().map(|n| n.dist2.sqrt()).collect(),
    )
}

fn with_scalar(mut cloud: PointCloud, name: &str, values: Vec<f32>) -> PointCloud {
    if values.len() == cloud.len() {
        cloud
            .attributes
            .insert(name.to_owned(), Attribute::Scalar(values));
    }
    cloud
}

/// The viewpoint camera as a small frustum (apex at the eye, the image rectangle at a
/// quarter of the distance to the target) and its line of sight.
#[must_use]
pub fn frustum_lines(camera: &Camera, target: [f32; 3]) -> Lines {
    let eye = glam::Vec3::from(camera.pose.position);
    let d = (glam::Vec3::from(target) - eye).length().max(1e-3);
    let z = 0.25 * d;
    let (w, h) = (
        camera.intrinsics.width as f32,
        camera.intrinsics.height as f32,
    );
    let c = [(0.0, 0.0), (w, 0.0), (w, h), (0.0, h)].map(|(u, v)| camera.unproject(u, v, z));
    let mut segments = Vec::new();
    for i in 0..4 {
        segments.push([eye.to_array(), c[i].to_array()]);
        segments.push([c[i].to_array(), c[(i + 1) % 4].to_array()]);
    }
    // The image's top edge is marked by a tick towards -y (OpenCV: y down).
    let top = 0.5 * (c[0] + c[1]);
    let up = (c[0] - c[3]).normalize_or_zero() * 0.15 * (c[1] - c[0]).length();
    segments.push([top.to_array(), (top + up).to_array()]);
    let accent = [MASK_SELECTED[0], MASK_SELECTED[1], MASK_SELECTED[2], 255];
    let mut colors = vec![accent; segments.len()];
    segments.push([eye.to_array(), target]);
    colors.push([MASK_OTHER[0], MASK_OTHER[1], MASK_OTHER[2], 255]);
    Lines {
        segments,
        colors,
        width_px: 2.0,
    }
}

impl PipelinePanel {
    /// Puts every stage result the shown stage needs into layers and shows only those.
    pub(super) fn refresh_layers(&mut self, host: &mut Host<'_>) {
        let shown = self.shown_stage();
        let at = |s: &[Stage]| shown.is_some_and(|x| s.contains(&x));
        let input = match self.result(Stage::Input) {
            Some(StageResult::Input(i)) => Some(Arc::clone(i)),
            _ => None,
        };
        let regions = match self.result(Stage::Regions) {
            Some(StageResult::Regions(r)) => Some(Arc::clone(r)),
            _ => None,
        };
        let scene = &mut *host.scene;
        if let Some(inp) = &input {
            let cloud = view::input_cloud(inp, regions.as_deref());
            let color = if regions.is_some() {
                ColorMode::Attribute(TASK_ATTRIBUTE.to_owned())
            } else {
                ColorMode::Solid(MASK_OTHER)
            };
            let visible = at(&[
                Stage::Input,
                Stage::Viewpoint,
                Stage::Depth,
                Stage::Regions,
                Stage::Align,
                Stage::Restore,
            ]);
            self.layers.input =
                Some(scene.put_cloud(self.layers.input, names::INPUT, cloud, color, visible));
        }
        self.refresh_viewpoint(input.as_deref(), &at, host);
        let scene = &mut *host.scene;
        let cand_stage = shown.filter(|&s| shows_candidates(s));
        let stage = cand_stage.unwrap_or(Stage::Fuse);
        if let Some((cloud, color)) = self.candidate_cloud(stage, self.candidate) {
            self.layers.candidate = Some(scene.put_cloud(
                self.layers.candidate,
                names::CANDIDATE,
                cloud,
                color,
                cand_stage.is_some(),
            ));
        } else if let Some(id) = self.layers.candidate {
            scene.set_visible_id(id, false);
        }
        let second = self.second.and_then(|j| self.candidate_cloud(stage, j));
        if let Some((cloud, color)) = second {
            let id = scene.put_cloud(
                self.layers.second,
                names::SECOND,
                cloud,
                color,
                cand_stage.is_some(),
            );
            scene.set_view(id, ViewId::Second);
            self.layers.second = Some(id);
        } else if let Some(id) = self.layers.second {
            scene.set_visible_id(id, false);
        }
        if let Some(StageResult::Restore(r)) = self.result(Stage::Restore) {
            let cloud = r.restored.clone();
            // Not the candidate's palette colour: candidate 0's is the task/selection orange.
            let color = ColorMode::Solid(crate::render::color::POINTS_DEFAULT);
            self.layers.restored = Some(scene.put_cloud(
                self.layers.restored,
                names::RESTORED,
                cloud,
                color,
                at(&[Stage::Restore]),
            ));
        } else if let Some(id) = self.layers.restored {
            scene.set_visible_id(id, false);
        }
    }

    /// The HPR-visible points and the viewpoint camera's frustum.
    fn refresh_viewpoint(
        &mut self,
        input: Option<&crate::pipeline::InputOutput>,
        at: &dyn Fn(&[Stage]) -> bool,
        host: &mut Host<'_>,
    ) {
        let (Some(inp), Some(StageResult::Viewpoint(v))) = (input, self.result(Stage::Viewpoint))
        else {
            if self.overlay.lines.is_some() {
                self.overlay.lines = None;
                self.overlay.dirty = true;
            }
            return;
        };
        let pts: Vec<[f32; 3]> = v
            .viewpoint
            .visible
            .iter()
            .filter_map(|&k| inp.cloud.positions.get(k).copied())
            .collect();
        let target = v.viewpoint.target;
        let camera = match self.result(Stage::Depth) {
            Some(StageResult::Depth(d)) => d.camera,
            _ => v
                .viewpoint
                .camera(crate::geom::camera::Intrinsics::default()),
        };
        let visible = at(&[Stage::Viewpoint, Stage::Depth]);
        let created = self.layers.visible.is_none();
        let id = host.scene.put_cloud(
            self.layers.visible,
            names::VISIBLE,
            PointCloud::from_positions(pts),
            ColorMode::Solid(MASK_SELECTED),
            visible,
        );
        if created {
            // The visible points are input points: drawn larger, so they show over the
            // input layer's splats at the same places.
            host.scene.scale_point_size(id, 1.6);
        }
        self.layers.visible = Some(id);
        self.overlay.lines = Some(frustum_lines(&camera, target));
        self.overlay.visible = visible;
        self.overlay.dirty = true;
    }

    /// Candidate `k` as `stage` has it, with its attributes and default colour.
    fn candidate_cloud(&self, stage: Stage, k: usize) -> Option<(PointCloud, ColorMode)> {
        let input = match self.result(Stage::Input) {
            Some(StageResult::Input(i)) => Some(&i.cloud.positions),
            _ => None,
        };
        // The palette after Rerun's candidate colour 0, which is the task/selection orange.
        let solid = ColorMode::Solid(candidate_color(k + 1));
        let generated = || -> Option<(PointCloud, ColorMode)> {
            let Some(StageResult::Generate(g)) = self.result(Stage::Generate) else {
                return None;
            };
            let regions = match self.result(Stage::Regions) {
                Some(StageResult::Regions(r)) => Some(&**r),
                _ => None,
            };
            let cloud = view::generated_cloud(g, regions, k)?;
            let own_mask =
                regions.is_some_and(|r| r.candidates.get(k).is_some_and(Option::is_some));
            let color = if stage == Stage::Regions && own_mask {
                ColorMode::Attribute(TASK_ATTRIBUTE.to_owned())
            } else if cloud.attributes.contains_key(crate::cloud::PART) {
                ColorMode::Attribute(crate::cloud::PART.to_owned())
            } else {
                solid.clone()
            };
            Some((cloud, color))
        };
        let aligned = || -> Option<(PointCloud, ColorMode)> {
            let Some(StageResult::Align(a)) = self.result(Stage::Align) else {
                return None;
            };
            let mut cloud = view::aligned_cloud(a, k)?;
            if let Some(inp) = input {
                let d = distances(&cloud.positions, inp);
                cloud = with_scalar(cloud, DISTANCE_ATTRIBUTE, d);
            }
            Some((cloud, solid.clone()))
        };
        let fused = || -> Option<(PointCloud, ColorMode)> {
            let Some(StageResult::Fuse(f)) = self.result(Stage::Fuse) else {
                return None;
            };
            let mut cloud = f.candidates.get(k)?.clone();
            if let Some(inp) = input {
                let d = distances(&cloud.positions, inp);
                cloud = with_scalar(cloud, DISTANCE_ATTRIBUTE, d);
            }
            // The model restores the chosen candidate only (stage 8): "restore" in the
            // gallery moves the residual to another.
            if let Some(StageResult::Restore(r)) = self.result(Stage::Restore)
                && r.chosen == k
            {
                let d = distances(&cloud.positions, &r.restored.positions);
                cloud = with_scalar(cloud, RESIDUAL_ATTRIBUTE, d);
            }
            Some((
                cloud,
                ColorMode::Attribute(crate::cloud::OBSERVED.to_owned()),
            ))
        };
        match stage {
            Stage::Generate | Stage::Regions => generated(),
            Stage::Align => aligned().or_else(generated),
            _ => fused().or_else(aligned).or_else(generated),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn frustum_starts_at_the_eye() {
        let cam = Camera::looking_at(
            crate::geom::camera::Intrinsics::default(),
            [0.0, 0.0, 1.0],
            [0.0, 0.0, 0.0],
        );
        let l = frustum_lines(&cam, [0.0, 0.0, 0.0]);
        assert_eq!(l.segments.len(), l.colors.len());
        assert_eq!(l.segments[0][0], [0.0, 0.0, 1.0]);
        // The image rectangle lies a quarter of the way to the target.
        assert!(
            (l.segments[0][1][2] - 0.75).abs() < 1e-4,
            "{:?}",
            l.segments[0]
        );
    }
}
