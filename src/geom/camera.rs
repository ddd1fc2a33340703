//! The one camera type of the crate, shared by depth rendering, the scanner, the renderer
//! and the Rerun logger.
//!
//! Convention (`OpenCV`, as PCN and most depth datasets): the camera looks along its +z, x
//! points right and y down in the image; pixel (u, v) has its centre at (u + ½, v + ½);
//! depth is the z coordinate in the camera frame (not the distance along the ray).

use glam::{Mat3, Vec3};
use serde::{Deserialize, Serialize};

/// Pinhole intrinsics, pixels.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Intrinsics {
    /// Image width.
    pub width: u32,
    /// Image height.
    pub height: u32,
    /// Focal length along x.
    pub fx: f32,
    /// Focal length along y.
    pub fy: f32,
    /// Principal point, x.
    pub cx: f32,
    /// Principal point, y.
    pub cy: f32,
}

impl Default for Intrinsics {
    /// The paper's (and OakInk-PartialPC's) defaults: 400×300, f = 250 px, centred.
    fn default() -> Self {
        Self::centered(400, 300, 250.0)
    }
}

impl Intrinsics {
    /// Square pixels, principal point at the image centre.
    #[must_use]
    pub fn centered(width: u32, height: u32, focal: f32) -> Self {
        Self {
            width,
            height,
            fx: focal,
            fy: focal,
            cx: width as f32 / 2.0,
            cy: height as f32 / 2.0,
        }
    }
}

/// Camera-to-world pose: `world = rotation · camera + position`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Pose {
    /// Columns are the camera's x, y, z axes in world coordinates.
    pub rotation: [[f32; 3]; 3],
    /// Camera centre in the world.
    pub position: [f32; 3],
}

impl Pose {
    /// A camera at `eye` looking at `target`, with `up` pointing up in the image
    /// (a fallback up is used when `up` is parallel to the view direction).
    #[must_use]
    pub fn look_at(eye: [f32; 3], target: [f32; 3], up: [f32; 3]) -> Self {
        let eye = Vec3::from(eye);
        let z = (Vec3::from(target) - eye).normalize_or(Vec3::Z);
        let mut up = Vec3::from(up).normalize_or(Vec3::Y);
        if z.cross(up).length_squared() < 1e-8 {
            up = if z.x.abs() < 0.9 { Vec3::X } else { Vec3::Z };
        }
        let x = z.cross(up).normalize();
        let y = z.cross(x);
        Self {
            rotation: Mat3::from_cols(x, y, z).to_cols_array_2d(),
            position: eye.to_array(),
        }
    }

    /// The rotation as a matrix (columns = camera axes).
    #[must_use]
    pub fn rotation_matrix(&self) -> Mat3 {
        Mat3::from_cols_array_2d(&self.rotation)
    }

    /// Direction the camera looks along (its +z), world frame.
    #[must_use]
    pub fn forward(&self) -> Vec3 {
        Vec3::from(self.rotation[2])
    }

    /// World point → camera frame.
    #[must_use]
    pub fn world_to_camera(&self, p: Vec3) -> Vec3 {
        self.rotation_matrix().transpose() * (p - Vec3::from(self.position))
    }

    /// Camera frame → world point.
    #[must_use]
    pub fn camera_to_world(&self, p: Vec3) -> Vec3 {
        self.rotation_matrix() * p + Vec3::from(self.position)
    }
}

/// A pinhole camera: intrinsics and pose.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Camera {
    /// Pixel geometry.
    pub intrinsics: Intrinsics,
    /// Where it is and where it looks.
    pub pose: Pose,
}

/// The sensor position a camera JSON gives: `camera.pose.position` (`tosc scan`'s
/// `scan.json`), `pose.position` or `position`, in that order. The error is the reason,
/// for the caller to prefix with the file.
///
/// # Errors
/// When none is there, or it is not three finite numbers.
pub fn sensor_position(json: &serde_json::Value) -> Result<[f32; 3], &'static str> {
    let position = ["/camera/pose/position", "/pose/position", "/position"]
        .iter()
        .find_map(|p| json.pointer(p))
        .ok_or("has no camera.pose.position, pose.position or position")?;
    let v: [f32; 3] = serde_json::from_value(position.clone())
        .map_err(|_| "the position is not three numbers")?;
    if v.iter().all(|x| x.is_finite()) {
        Ok(v)
    } else {
        Err("the position is not finite")
    }
}

/// Gravity's up in a scan's camera file (`up`, or `camera.up`): the virtual scanner writes
/// the object frame's +y there, a real rig its IMU's up in the cloud's frame.
///
/// # Errors
/// A short reason when the file has no `up` or it is not a non-zero finite triple.
pub fn sensor_up(json: &serde_json::Value) -> Result<[f32; 3], &'static str> {
    let up = ["/up", "/camera/up"]
        .iter()
        .find_map(|p| json.pointer(p))
        .ok_or("has no up (gravity's up in the cloud's frame)")?;
    let v: [f32; 3] =
        serde_json::from_value(up.clone()).map_err(|_| "its up is not three numbers")?;
    if v.iter().all(|x| x.is_finite()) && v.iter().any(|&x| x != 0.0) {
        Ok(v)
    } else {
        Err("its up is zero or not finite")
    }
}

impl Camera {
    /// A camera with the default intrinsics at `eye` looking at `target`, world up +y.
    #[must_use]
    pub fn looking_at(intrinsics: Intrinsics, eye: [f32; 3], target: [f32; 3]) -> Self {
        Self {
            intrinsics,
            pose: Pose::look_at(eye, target, [0.0, 1.0, 0.0]),
        }
    }

    /// Projects a world point: continuous pixel coordinates (u, v) and depth, or `None`
    /// behind the camera.
    #[must_use]
    pub fn project(&self, p: Vec3) -> Option<(f32, f32, f32)> {
        let c = self.pose.world_to_camera(p);
        if c.z <= 1e-9 {
            return None;
        }
        let k = &self.intrinsics;
        Some((k.fx * c.x / c.z + k.cx, k.fy * c.y / c.z + k.cy, c.z))
    }

    /// The world point at continuous pixel coordinates (u, v) and depth `z`.
    #[must_use]
    pub fn unproject(&self, u: f32, v: f32, z: f32) -> Vec3 {
        let k = &self.intrinsics;
        let c = Vec3::new((u - k.cx) / k.fx * z, (v - k.cy) / k.fy * z, z);
        self.pose.camera_to_world(c)
    }

    /// Unit direction (world frame) of the ray through the centre of pixel (px, py).
    #[must_use]
    pub fn pixel_ray(&self, px: u32, py: u32) -> Vec3 {
        let k = &self.intrinsics;
        let c = Vec3::new(
            (px as f32 + 0.5 - k.cx) / k.fx,
            (py as f32 + 0.5 - k.cy) / k.fy,
            1.0,
        );
        (self.pose.rotation_matrix() * c).normalize()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn look_at_axes_and_round_trip() {
        let cam = Camera::looking_at(Intrinsics::default(), [0.0, 0.0, 0.5], [0.0; 3]);
        // Looking down -z with +y up: image x is world +x, image y is world -y.
        let r = cam.pose.rotation_matrix();
        assert!((r.x_axis - Vec3::X).length() < 1e-6);
        assert!((r.y_axis + Vec3::Y).length() < 1e-6);
        let p = Vec3::new(0.03, -0.02, 0.1);
        let (u, v, z) = cam.project(p).unwrap();
        assert!((z - 0.4).abs() < 1e-6);
        assert!((cam.unproject(u, v, z) - p).length() < 1e-6);
        // The centre of the image sees the target.
        let (u0, v0, _) = cam.project(Vec3::ZERO).unwrap();
        assert!((u0 - 200.0).abs() < 1e-4 && (v0 - 150.0).abs() < 1e-4);
    }
}
