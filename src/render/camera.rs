//! The viewer's camera: an orbit controller (orbit, pan, zoom, fit, named presets) that
//! produces the crate's one pinhole type, [`geom::camera::Camera`](crate::geom::camera::Camera),
//! and the matrices that take that pinhole to wgpu clip space.
//!
//! There is no second camera convention: the renderer draws with a `geom` [`Camera`]
//! (`OpenCV`: looks along +z, x right, y down, pixel centres at +½), so a render with a
//! depth camera's intrinsics and pose puts every point on the pixel `Camera::project`
//! gives. The orbit controller only decides where that camera is.
//!
//! Depth uses reverse Z with an infinite far plane (`ndc_z = near / z`, cleared to 0,
//! compared with `Greater`): the precision is spread evenly in log depth, so a 0.1 mm
//! detail at 1 m and a 1 m scene both resolve, and no far plane can clip.

use glam::{Mat3, Mat4, Vec3, Vec4};
use serde::{Deserialize, Serialize};

use crate::cloud::Bounds;
use crate::geom::camera::{Camera, Intrinsics, Pose};

/// Named viewpoints around a scene. World up is +y (the object frame of `shapes`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Preset {
    /// From +z towards −z: x right, y up.
    Front,
    /// From −z: −x right, y up.
    Back,
    /// From +x (the right side): −z right, y up.
    Side,
    /// From −x: z right, y up.
    Left,
    /// From +y straight down: x right, −z up.
    Top,
    /// From −y straight up: x right, z up.
    Bottom,
    /// Three-quarter view from the front right, 30° above.
    Iso,
}

impl Preset {
    /// Every preset, in a fixed order.
    pub const ALL: [Self; 7] = [
        Self::Front,
        Self::Back,
        Self::Side,
        Self::Left,
        Self::Top,
        Self::Bottom,
        Self::Iso,
    ];

    /// The CLI name (`front`, `side`, ...).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Front => "front",
            Self::Back => "back",
            Self::Side => "side",
            Self::Left => "left",
            Self::Top => "top",
            Self::Bottom => "bottom",
            Self::Iso => "iso",
        }
    }

    /// Yaw and pitch, degrees (see [`OrbitCamera`]).
    #[must_use]
    pub fn angles(self) -> (f32, f32) {
        match self {
            Self::Front => (0.0, 0.0),
            Self::Back => (180.0, 0.0),
            Self::Side => (90.0, 0.0),
            Self::Left => (-90.0, 0.0),
            Self::Top => (0.0, 90.0),
            Self::Bottom => (0.0, -90.0),
            Self::Iso => (35.0, 30.0),
        }
    }
}

impl std::str::FromStr for Preset {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        let key = s.trim().to_ascii_lowercase();
        Self::ALL
            .into_iter()
            .find(|p| p.name() == key || (key == "right" && *p == Self::Side))
            .ok_or_else(|| {
                format!(
                    "unknown camera preset {s:?} (expected front, back, side, left, top, \
                     bottom or iso)"
                )
            })
    }
}

/// An orbit camera around `target`, world up +y.
///
/// The eye sits at `target + distance · (cos p · sin y, sin p, cos p · cos y)` for yaw `y`
/// and pitch `p`: yaw 0, pitch 0 looks from +z at the front; pitch 90° looks straight
/// down. Image right is always horizontal (`(cos y, 0, −sin y)`), so the poles need no
/// special case. Serialised as JSON to repeat a screenshot exactly.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct OrbitCamera {
    /// Point looked at and orbited around, metres.
    pub target: [f32; 3],
    /// Eye to target, metres.
    pub distance: f32,
    /// Rotation about +y, degrees.
    pub yaw_deg: f32,
    /// Elevation above the horizontal, degrees, clamped to ±90.
    pub pitch_deg: f32,
    /// Vertical field of view, degrees.
    pub fov_y_deg: f32,
}

impl Default for OrbitCamera {
    fn default() -> Self {
        Self {
            target: [0.0; 3],
            distance: 1.0,
            yaw_deg: 0.0,
            pitch_deg: 0.0,
            fov_y_deg: DEFAULT_FOV_Y_DEG,
        }
    }
}

/// Vertical field of view of presets: that of the paper's depth camera (300 px high,
/// f = 250 px: 2·atan(150/250) ≈ 61.9°), so a preset looks like the depth stage's view.
pub const DEFAULT_FOV_Y_DEG: f32 = 61.927_513;

/// Space left around fitted bounds (1.0 = the bounding sphere touches the image edge).
const FIT_MARGIN: f32 = 1.08;

impl OrbitCamera {
    /// A preset view of `bounds` fitted to an image of `aspect` = width / height.
    #[must_use]
    pub fn preset(preset: Preset, bounds: &Bounds, aspect: f32) -> Self {
        let (yaw_deg, pitch_deg) = preset.angles();
        let mut cam = Self {
            yaw_deg,
            pitch_deg,
            ..Self::default()
        };
        cam.fit(bounds, aspect);
        cam
    }

    /// Unit vector from the target to the eye.
    #[must_use]
    pub fn back_dir(&self) -> Vec3 {
        let (y, p) = (self.yaw_deg.to_radians(), self.pitch_deg.to_radians());
        Vec3::new(p.cos() * y.sin(), p.sin(), p.cos() * y.cos())
    }

    /// The eye position, metres.
    #[must_use]
    pub fn eye(&self) -> Vec3 {
        Vec3::from(self.target) + self.distance * self.back_dir()
    }

    /// Camera-to-world rotation (`OpenCV` axes: columns are image right, image down,
    /// forward).
    #[must_use]
    pub fn rotation(&self) -> Mat3 {
        let y = self.yaw_deg.to_radians();
        let z = -self.back_dir();
        let x = Vec3::new(y.cos(), 0.0, -y.sin());
        // x × y = z for a right-handed frame, so y = z × x (image down).
        Mat3::from_cols(x, z.cross(x), z)
    }

    /// The pose, as the crate's camera type holds it.
    #[must_use]
    pub fn pose(&self) -> Pose {
        Pose {
            rotation: self.rotation().to_cols_array_2d(),
            position: self.eye().to_array(),
        }
    }

    /// Square-pixel, centred intrinsics for a `width` × `height` image and this field of
    /// view.
    #[must_use]
    pub fn intrinsics(&self, width: u32, height: u32) -> Intrinsics {
        let half = (0.5 * self.fov_y_deg.clamp(1.0, 170.0)).to_radians();
        Intrinsics::centered(width, height, 0.5 * height as f32 / half.tan())
    }

    /// The pinhole for a `width` × `height` image.
    #[must_use]
    pub fn to_camera(&self, width: u32, height: u32) -> Camera {
        Camera {
            intrinsics: self.intrinsics(width, height),
            pose: self.pose(),
        }
    }

    /// The orbit camera closest to `camera`, orbiting the point `target_distance` in front
    /// of it. Position, forward direction and vertical field of view are kept; roll and an
    /// off-centre principal point are not representable and are dropped (render with the
    /// `Camera` itself, [`CameraSpec::Pinhole`], to keep them).
    #[must_use]
    pub fn from_camera(camera: &Camera, target_distance: f32) -> Self {
        let forward = camera.pose.forward().normalize_or(Vec3::NEG_Z);
        let eye = Vec3::from(camera.pose.position);
        let back = -forward;
        let pitch = back.y.clamp(-1.0, 1.0).asin();
        let yaw = if back.x.abs() + back.z.abs() < 1e-6 {
            // Straight up or down: yaw is the image-right direction's heading.
            let right = Vec3::from(camera.pose.rotation[0]);
            (-right.z).atan2(right.x)
        } else {
            back.x.atan2(back.z)
        };
        let k = &camera.intrinsics;
        let fov_y = 2.0 * (0.5 * k.height as f32 / k.fy).atan();
        Self {
            target: (eye + forward * target_distance).to_array(),
            distance: target_distance,
            yaw_deg: yaw.to_degrees(),
            pitch_deg: pitch.to_degrees(),
            fov_y_deg: fov_y.to_degrees(),
        }
    }

    /// Centres `bounds` and backs off until its bounding sphere fits the narrower field of
    /// view of an image of `aspect` = width / height.
    pub fn fit(&mut self, bounds: &Bounds, aspect: f32) {
        let radius = (0.5 * bounds.diagonal()).max(1e-4);
        let half_y = (0.5 * self.fov_y_deg.clamp(1.0, 170.0)).to_radians();
        let half_x = (half_y.tan() * aspect.max(1e-3)).atan();
        let half = half_y.min(half_x);
        self.target = bounds.center();
        self.distance = FIT_MARGIN * radius / half.sin();
    }

    /// Turns the eye around the target: `d_yaw` and `d_pitch` in degrees (pitch clamped).
    pub fn orbit(&mut self, d_yaw_deg: f32, d_pitch_deg: f32) {
        self.yaw_deg = (self.yaw_deg + d_yaw_deg).rem_euclid(360.0);
        self.pitch_deg = (self.pitch_deg + d_pitch_deg).clamp(-90.0, 90.0);
    }

    /// Moves the target (and eye) so the scene follows a drag of (`dx`, `dy`) pixels on an
    /// image `height` pixels high (right and down positive, as in the image).
    pub fn pan(&mut self, dx: f32, dy: f32, height: u32) {
        let k = self.intrinsics(height.max(1), height.max(1));
        let metres_per_px = self.distance / k.fy;
        let r = self.rotation();
        // Dragging right moves the scene right: the camera moves left.
        let shift = -(r.x_axis * dx + r.y_axis * dy) * metres_per_px;
        self.target = (Vec3::from(self.target) + shift).to_array();
    }

    /// Scales the distance to the target by `factor` (< 1 zooms in).
    pub fn zoom(&mut self, factor: f32) {
        if factor.is_finite() && factor > 0.0 {
            self.distance = (self.distance * factor).max(1e-5);
        }
    }
}

/// How a render's camera is given: what `--camera` and the app's saved views hold.
///
/// JSON: `{"preset": "front"}`, `{"orbit": {...}}` or `{"pinhole": {"intrinsics": ...,
/// "pose": ...}}` (the `geom` camera's serde form, as written beside depth PNGs).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum CameraSpec {
    /// A named view fitted to the scene bounds.
    Preset(Preset),
    /// An orbit camera; the image size comes from the render.
    Orbit(OrbitCamera),
    /// An exact pinhole. When the render size differs, the intrinsics are scaled to it.
    Pinhole(Camera),
}

impl CameraSpec {
    /// The pinhole for a `width` × `height` render of a scene with `bounds`.
    #[must_use]
    pub fn resolve(&self, bounds: &Bounds, width: u32, height: u32) -> Camera {
        match self {
            Self::Preset(p) => OrbitCamera::preset(*p, bounds, width as f32 / height.max(1) as f32)
                .to_camera(width, height),
            Self::Orbit(o) => o.to_camera(width, height),
            Self::Pinhole(c) => Camera {
                intrinsics: scale_intrinsics(&c.intrinsics, width, height),
                pose: c.pose,
            },
        }
    }
}

/// Any JSON that names a camera: a [`CameraSpec`], a bare `geom` camera, or a depth
/// PNG's sidecar (`{"camera": ...}`).
#[derive(Deserialize)]
#[serde(untagged)]
enum AnyCamera {
    Spec(CameraSpec),
    Pinhole(Camera),
    Sidecar { camera: Camera },
}

impl CameraSpec {
    /// Parses a camera from JSON: `{"preset": ...}`, `{"orbit": ...}`, `{"pinhole": ...}`,
    /// a bare `geom` camera (`{"intrinsics": ..., "pose": ...}`), or a depth sidecar as
    /// `tosc depth` writes beside its PNG (so a render can repeat a depth camera's view).
    ///
    /// # Errors
    /// A message listing the accepted forms, with serde's reason when the JSON is
    /// malformed.
    pub fn from_json(text: &str) -> Result<Self, String> {
        if let Err(e) = serde_json::from_str::<serde_json::Value>(text) {
            return Err(format!("malformed camera JSON: {e}"));
        }
        match serde_json::from_str::<AnyCamera>(text) {
            Ok(AnyCamera::Spec(s)) => Ok(s),
            Ok(AnyCamera::Pinhole(c) | AnyCamera::Sidecar { camera: c }) => Ok(Self::Pinhole(c)),
            Err(_) => Err(
                "camera JSON must be {\"preset\": NAME}, {\"orbit\": {target, distance, \
                 yaw_deg, pitch_deg, fov_y_deg}}, {\"pinhole\": {intrinsics, pose}}, a bare \
                 {intrinsics, pose}, or a depth sidecar with a \"camera\" field"
                    .to_owned(),
            ),
        }
    }
}

/// `k` for an image of `width` × `height`: focal lengths and principal point scale with
/// the image, so each scene point keeps its relative image position.
#[must_use]
pub fn scale_intrinsics(k: &Intrinsics, width: u32, height: u32) -> Intrinsics {
    if (k.width, k.height) == (width, height) {
        return *k;
    }
    let sx = width as f32 / k.width.max(1) as f32;
    let sy = height as f32 / k.height.max(1) as f32;
    Intrinsics {
        width,
        height,
        fx: k.fx * sx,
        fy: k.fy * sy,
        cx: k.cx * sx,
        cy: k.cy * sy,
    }
}

/// World → camera frame (`OpenCV` axes), the inverse of the pose.
#[must_use]
pub fn view_matrix(pose: &Pose) -> Mat4 {
    let r = pose.rotation_matrix();
    let rt = r.transpose();
    let t = -(rt * Vec3::from(pose.position));
    Mat4::from_cols(
        rt.x_axis.extend(0.0),
        rt.y_axis.extend(0.0),
        rt.z_axis.extend(0.0),
        t.extend(1.0),
    )
}

/// Camera frame → wgpu clip space for pinhole `k`, reverse Z with an infinite far plane.
///
/// A camera-frame point (X, Y, Z) lands at framebuffer coordinates
/// (fx·X/Z + cx, fy·Y/Z + cy), exactly `Camera::project`'s (u, v): wgpu's framebuffer
/// has its origin top-left with pixel centres at +½ like the `geom` convention, and NDC y
/// points up while image v points down, hence the sign on the y row. Depth is
/// `near / Z`: 1 at the near plane, → 0 at infinity.
#[must_use]
pub fn projection_matrix(k: &Intrinsics, near: f32) -> Mat4 {
    let (w, h) = (k.width.max(1) as f32, k.height.max(1) as f32);
    // Rows of the matrix, applied to (X, Y, Z, 1).
    let row_x = Vec4::new(2.0 * k.fx / w, 0.0, 2.0 * k.cx / w - 1.0, 0.0);
    let row_y = Vec4::new(0.0, -2.0 * k.fy / h, 1.0 - 2.0 * k.cy / h, 0.0);
    let row_z = Vec4::new(0.0, 0.0, 0.0, near);
    let row_w = Vec4::new(0.0, 0.0, 1.0, 0.0);
    Mat4::from_cols(row_x, row_y, row_z, row_w).transpose()
}

#[cfg(test)]
mod tests {
    use super::*;

    fn unit_bounds() -> Bounds {
        Bounds {
            min: [-0.1, -0.05, -0.02],
            max: [0.1, 0.15, 0.02],
        }
    }

    #[test]
    fn projection_matches_geom_camera() {
        let intr = Intrinsics {
            width: 400,
            height: 300,
            fx: 260.0,
            fy: 240.0,
            cx: 190.0,
            cy: 160.0,
        };
        let cam = Camera::looking_at(intr, [0.3, 0.2, 0.5], [0.0, 0.05, 0.0]);
        let clip_from_world = projection_matrix(&intr, 0.01) * view_matrix(&cam.pose);
        for p in [
            Vec3::new(0.0, 0.0, 0.0),
            Vec3::new(0.05, -0.03, 0.02),
            Vec3::new(-0.1, 0.1, -0.05),
        ] {
            let (u, v, z) = cam.project(p).unwrap();
            let c = clip_from_world * p.extend(1.0);
            let ndc = c.truncate() / c.w;
            let fu = (ndc.x + 1.0) * 0.5 * 400.0;
            let fv = (1.0 - ndc.y) * 0.5 * 300.0;
            assert!(
                (fu - u).abs() < 1e-3 && (fv - v).abs() < 1e-3,
                "{p}: {fu},{fv} vs {u},{v}"
            );
            assert!((c.w - z).abs() < 1e-5);
            assert!((ndc.z - 0.01 / z).abs() < 1e-6);
        }
    }

    #[test]
    fn presets_look_the_right_way() {
        let b = unit_bounds();
        let front = OrbitCamera::preset(Preset::Front, &b, 4.0 / 3.0).to_camera(400, 300);
        // Front: +x is to the right, +y is up (smaller v).
        let c = Vec3::from(b.center());
        let (u0, v0, _) = front.project(c).unwrap();
        assert!((u0 - 200.0).abs() < 1e-3 && (v0 - 150.0).abs() < 1e-3);
        let (u1, v1, _) = front.project(c + Vec3::X * 0.05).unwrap();
        assert!(u1 > u0 + 1.0 && (v1 - v0).abs() < 1e-3);
        let (_, v2, _) = front.project(c + Vec3::Y * 0.05).unwrap();
        assert!(v2 < v0 - 1.0);
        // Side (from +x): −z is to the right.
        let side = OrbitCamera::preset(Preset::Side, &b, 1.0).to_camera(300, 300);
        let (u0, _, _) = side.project(c).unwrap();
        let (u1, _, _) = side.project(c - Vec3::Z * 0.05).unwrap();
        assert!(u1 > u0 + 1.0);
        assert!(side.pose.forward().dot(Vec3::NEG_X) > 0.999);
        // Top (from +y): x right, −z up.
        let top = OrbitCamera::preset(Preset::Top, &b, 1.0).to_camera(300, 300);
        assert!(top.pose.forward().dot(Vec3::NEG_Y) > 0.999);
        let (u0, v0, _) = top.project(c).unwrap();
        let (u1, _, _) = top.project(c + Vec3::X * 0.05).unwrap();
        let (_, v2, _) = top.project(c - Vec3::Z * 0.05).unwrap();
        assert!(u1 > u0 + 1.0 && v2 < v0 - 1.0);
        // The rotation is orthonormal and right-handed everywhere.
        for p in Preset::ALL {
            let r = OrbitCamera::preset(p, &b, 1.0).rotation();
            assert!((r.determinant() - 1.0).abs() < 1e-5);
            assert!((r.transpose() * r - Mat3::IDENTITY).abs_diff_eq(Mat3::ZERO, 1e-5));
        }
    }

    #[test]
    fn fit_keeps_every_corner_inside() {
        let b = unit_bounds();
        for p in Preset::ALL {
            for (w, h) in [(320, 240), (240, 320), (400, 400)] {
                let cam = OrbitCamera::preset(p, &b, w as f32 / h as f32).to_camera(w, h);
                for i in 0..8 {
                    let corner = Vec3::new(
                        if i & 1 == 0 { b.min[0] } else { b.max[0] },
                        if i & 2 == 0 { b.min[1] } else { b.max[1] },
                        if i & 4 == 0 { b.min[2] } else { b.max[2] },
                    );
                    let (u, v, _) = cam.project(corner).unwrap();
                    assert!(u > 0.0 && u < w as f32 && v > 0.0 && v < h as f32, "{p:?}");
                }
            }
        }
    }

    #[test]
    fn from_camera_round_trips_and_controls_move() {
        let mut orbit = OrbitCamera {
            target: [0.1, 0.2, -0.1],
            distance: 0.7,
            yaw_deg: 40.0,
            pitch_deg: -25.0,
            fov_y_deg: 50.0,
        };
        let cam = orbit.to_camera(320, 240);
        let back = OrbitCamera::from_camera(&cam, 0.7);
        assert!((Vec3::from(back.target) - Vec3::from(orbit.target)).length() < 1e-5);
        assert!((back.yaw_deg - 40.0).abs() < 1e-3 && (back.pitch_deg + 25.0).abs() < 1e-3);
        assert!((back.fov_y_deg - 50.0).abs() < 1e-3);
        // A depth-stage camera (Pose::look_at) converts and renders the same view.
        let depth_cam = Camera::looking_at(Intrinsics::default(), [0.0, 0.3, 0.5], [0.0; 3]);
        let o = OrbitCamera::from_camera(&depth_cam, 0.5_f32.hypot(0.3));
        let again = o.to_camera(400, 300);
        let p = Vec3::new(0.02, 0.01, -0.03);
        let (u, v, _) = depth_cam.project(p).unwrap();
        let (u2, v2, _) = again.project(p).unwrap();
        assert!((u - u2).abs() < 1e-2 && (v - v2).abs() < 1e-2);

        // Pan by 10 px right moves the target's image 10 px right.
        let p = Vec3::from(orbit.target) + Vec3::new(0.01, 0.0, 0.0);
        let before = orbit.to_camera(320, 240).project(p).unwrap();
        orbit.pan(10.0, -4.0, 240);
        let after = orbit.to_camera(320, 240).project(p).unwrap();
        assert!(
            (after.0 - before.0 - 10.0).abs() < 0.2,
            "{before:?} {after:?}"
        );
        assert!((after.1 - before.1 + 4.0).abs() < 0.2);
        let d = orbit.distance;
        orbit.zoom(0.5);
        assert!((orbit.distance - 0.5 * d).abs() < 1e-6);
        orbit.orbit(10.0, 200.0);
        assert_eq!(orbit.pitch_deg, 90.0);
    }

    #[test]
    fn spec_json_forms() {
        let b = unit_bounds();
        let s: CameraSpec = serde_json::from_str(r#"{"preset":"top"}"#).unwrap();
        assert_eq!(s, CameraSpec::Preset(Preset::Top));
        let o: CameraSpec =
            serde_json::from_str(r#"{"orbit":{"distance":2.0,"yaw_deg":10}}"#).unwrap();
        let CameraSpec::Orbit(o) = o else { panic!() };
        assert_eq!(o.fov_y_deg, DEFAULT_FOV_Y_DEG);
        let cam = Camera::looking_at(Intrinsics::default(), [0.0, 0.0, 1.0], [0.0; 3]);
        let p = CameraSpec::Pinhole(cam);
        let json = serde_json::to_string(&p).unwrap();
        let back: CameraSpec = serde_json::from_str(&json).unwrap();
        assert_eq!(back, p);
        // Bare cameras and depth sidecars are pinholes too.
        let bare = serde_json::to_string(&cam).unwrap();
        assert_eq!(CameraSpec::from_json(&bare), Ok(p));
        let sidecar = format!(r#"{{"format":"tosc-depth","version":1,"camera":{bare}}}"#);
        assert_eq!(CameraSpec::from_json(&sidecar), Ok(p));
        assert_eq!(CameraSpec::from_json(&json), Ok(p));
        assert!(
            CameraSpec::from_json(r#"{"fov": 3}"#)
                .unwrap_err()
                .contains("preset")
        );
        assert!(
            CameraSpec::from_json("{")
                .unwrap_err()
                .contains("malformed")
        );
        // Half-size render: intrinsics scale, projections scale.
        let half = p.resolve(&b, 200, 150);
        let (u, v, _) = cam.project(Vec3::new(0.05, 0.02, 0.0)).unwrap();
        let (u2, v2, _) = half.project(Vec3::new(0.05, 0.02, 0.0)).unwrap();
        assert!((u2 - 0.5 * u).abs() < 1e-3 && (v2 - 0.5 * v).abs() < 1e-3);
    }
}
