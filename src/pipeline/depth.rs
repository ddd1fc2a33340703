//! Stage 2: the depth image `I_depth` of the input from the chosen viewpoint (PCN/OakInk
//! convention: 400×300, f = 250 px by default). Only the HPR-visible points are splatted,
//! so back-surface discs cannot show through the gaps of a sparse cloud.

use serde::{Deserialize, Serialize};

use super::{InputOutput, StageError, ViewpointOutput};
use crate::geom::camera::Camera;
use crate::geom::depth::{DepthImage, SplatParams, render_cloud};
use crate::geom::viewpoint::ViewpointParams;

/// Parameters of stage 2 (the intrinsics are the viewpoint stage's).
#[derive(Debug, Clone, Copy, PartialEq, Default, Serialize, Deserialize)]
#[serde(default)]
pub struct DepthParams {
    /// Splat size (default: 0.75 × the median point spacing, in metres).
    pub splat: SplatParams,
}

/// Stage 2's result.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct DepthOutput {
    /// The depth image (metres along the camera z; 0 = no depth).
    pub image: DepthImage,
    /// Its camera.
    pub camera: Camera,
}

/// Renders the depth image.
///
/// # Errors
/// [`StageError::Invalid`] when no pixel receives depth.
pub fn run(
    input: &InputOutput,
    vp: &ViewpointOutput,
    vp_params: &ViewpointParams,
    params: &DepthParams,
) -> Result<DepthOutput, StageError> {
    let camera = vp.viewpoint.camera(vp_params.intrinsics);
    let visible: Vec<[f32; 3]> = vp
        .viewpoint
        .visible
        .iter()
        .filter_map(|&i| input.cloud.positions.get(i).copied())
        .collect();
    let image = render_cloud(&visible, &camera, &params.splat);
    if image.valid_count() == 0 {
        return Err(StageError::Invalid(
            "the depth image is empty: no visible point falls inside the camera's view".into(),
        ));
    }
    Ok(DepthOutput { image, camera })
}
