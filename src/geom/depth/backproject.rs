//! Back-projection: a depth image and its camera back to a point cloud (one point per
//! valid pixel, at the pixel centre), keeping which pixel each point came from so that
//! per-pixel labels (the mesh face ids of [`super::render_mesh`], hence part labels) can
//! be carried over by a scanner.

use super::DepthImage;
use crate::cloud::PointCloud;
use crate::geom::GeomError;
use crate::geom::camera::Camera;

/// The world point seen at each pixel with depth > 0 (finite), in row-major pixel order,
/// at the centre of the pixel: `camera.unproject(x + ½, y + ½, depth)`.
///
/// # Errors
/// [`GeomError::InvalidParameter`] when the image size differs from the camera's or the
/// depth buffer from the image size.
pub fn backproject(image: &DepthImage, camera: &Camera) -> Result<PointCloud, GeomError> {
    backproject_with_pixels(image, camera).map(|(cloud, _)| cloud)
}

/// [`backproject`], also returning the row-major pixel index (`y · width + x`) of each
/// point: `image.face.as_ref().map(|f| f[pixel])` is then the mesh face a point lies on.
///
/// # Errors
/// As [`backproject`].
pub fn backproject_with_pixels(
    image: &DepthImage,
    camera: &Camera,
) -> Result<(PointCloud, Vec<u32>), GeomError> {
    let (w, h) = (image.width, image.height);
    if (camera.intrinsics.width, camera.intrinsics.height) != (w, h) {
        return Err(GeomError::InvalidParameter {
            name: "camera",
            detail: format!(
                "the image is {w}x{h} but the camera is {}x{}",
                camera.intrinsics.width, camera.intrinsics.height
            ),
        });
    }
    if image.depth.len() != w as usize * h as usize {
        return Err(GeomError::InvalidParameter {
            name: "image",
            detail: format!("{} depth values for a {w}x{h} image", image.depth.len()),
        });
    }
    let mut positions = Vec::new();
    let mut pixels = Vec::new();
    for (i, &z) in image.depth.iter().enumerate() {
        if z > 0.0 && z.is_finite() {
            let (x, y) = (i as u32 % w, i as u32 / w);
            let p = camera.unproject(x as f32 + 0.5, y as f32 + 0.5, z);
            positions.push(p.to_array());
            pixels.push(i as u32);
        }
    }
    Ok((PointCloud::from_positions(positions), pixels))
}
