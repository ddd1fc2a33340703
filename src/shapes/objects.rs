//! The procedural object library: one parameter struct per [`Category`], drawn from a seed
//! and built as a union of closed, labelled parts.
//!
//! Parts are separate closed meshes that may interpenetrate where they join (a mug
//! handle's capped ends sit inside the wall, a bottle's neck starts inside the shoulder),
//! so each part is watertight on its own and the union renders and samples like the real
//! object — except that surface sampling also sees the few buried patches (the handle's
//! end caps inside the wall), a known cost of not computing a boolean union.
//!
//! Sizes are in metres and follow common household objects (a mug 8.5–10.5 cm tall, a
//! knife 20–30 cm long). Upright objects stand along +y; long tools (knife, spatula, pen)
//! lie along x with their flat side horizontal (spatula) or vertical (knife blade, edge
//! down); the bounding box is centred at the origin.

use std::f32::consts::{FRAC_PI_2, PI};

use glam::{Affine3A, Vec3};
use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;
use serde::{Deserialize, Serialize};

use super::build::{
    Edges, Section, Tube, TubeEnds, bezier, center_bounds, extrude, merge, revolve, rounded_box,
    sweep_tube, transformed, translated,
};
use super::{Category, ShapeError};
use crate::cloud::TriMesh;

/// Steps around vessels and bottles.
const SEGMENTS: u32 = 48;
/// Steps around thin revolved parts (pen, nozzle).
const THIN_SEGMENTS: u32 = 24;
/// Vertices around a swept handle.
const TUBE_SIDES: u32 = 16;
/// Centre-line samples along a swept handle.
const TUBE_SAMPLES: usize = 32;

fn require(ok: bool, name: &'static str, detail: impl Into<String>) -> Result<(), ShapeError> {
    if ok {
        Ok(())
    } else {
        Err(ShapeError::InvalidParameter {
            name,
            detail: detail.into(),
        })
    }
}

fn positive(values: &[(&'static str, f32)]) -> Result<(), ShapeError> {
    for &(name, v) in values {
        require(
            v.is_finite() && v > 0.0,
            name,
            format!("must be positive, got {v}"),
        )?;
    }
    Ok(())
}

fn uniform(rng: &mut ChaCha8Rng, lo: f32, hi: f32) -> f32 {
    rng.random_range(lo..hi)
}

/// Parameters of one object, tagged by category in JSON (`{"category": "mug", ...}`).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(tag = "category", rename_all = "snake_case")]
pub enum ShapeParams {
    /// See [`MugParams`].
    Mug(MugParams),
    /// See [`CupParams`].
    Cup(CupParams),
    /// See [`BowlParams`].
    Bowl(BowlParams),
    /// See [`BottleParams`].
    Bottle(BottleParams),
    /// See [`CylinderBottleParams`].
    CylinderBottle(CylinderBottleParams),
    /// See [`KnifeParams`].
    Knife(KnifeParams),
    /// See [`HammerParams`].
    Hammer(HammerParams),
    /// See [`FryingpanParams`].
    Fryingpan(FryingpanParams),
    /// See [`SpatulaParams`].
    Spatula(SpatulaParams),
    /// See [`TriggerSprayerParams`].
    TriggerSprayer(TriggerSprayerParams),
    /// See [`PenParams`].
    Pen(PenParams),
}

impl ShapeParams {
    /// Parameters for `category` drawn from `seed` (`ChaCha8Rng`), inside the ranges
    /// documented on each field.
    #[must_use]
    pub fn sample(category: Category, seed: u64) -> Self {
        let rng = &mut ChaCha8Rng::seed_from_u64(seed);
        match category {
            Category::Mug => Self::Mug(MugParams::sample(rng)),
            Category::Cup => Self::Cup(CupParams::sample(rng)),
            Category::Bowl => Self::Bowl(BowlParams::sample(rng)),
            Category::Bottle => Self::Bottle(BottleParams::sample(rng)),
            Category::CylinderBottle => Self::CylinderBottle(CylinderBottleParams::sample(rng)),
            Category::Knife => Self::Knife(KnifeParams::sample(rng)),
            Category::Hammer => Self::Hammer(HammerParams::sample(rng)),
            Category::Fryingpan => Self::Fryingpan(FryingpanParams::sample(rng)),
            Category::Spatula => Self::Spatula(SpatulaParams::sample(rng)),
            Category::TriggerSprayer => Self::TriggerSprayer(TriggerSprayerParams::sample(rng)),
            Category::Pen => Self::Pen(PenParams::sample(rng)),
        }
    }

    /// The category these parameters build.
    #[must_use]
    pub fn category(&self) -> Category {
        match self {
            Self::Mug(_) => Category::Mug,
            Self::Cup(_) => Category::Cup,
            Self::Bowl(_) => Category::Bowl,
            Self::Bottle(_) => Category::Bottle,
            Self::CylinderBottle(_) => Category::CylinderBottle,
            Self::Knife(_) => Category::Knife,
            Self::Hammer(_) => Category::Hammer,
            Self::Fryingpan(_) => Category::Fryingpan,
            Self::Spatula(_) => Category::Spatula,
            Self::TriggerSprayer(_) => Category::TriggerSprayer,
            Self::Pen(_) => Category::Pen,
        }
    }

    /// Builds the labelled mesh (parts named as [`Category::parts`]), bounding box centred
    /// at the origin.
    ///
    /// # Errors
    /// [`ShapeError::InvalidParameter`] naming the parameter that makes no valid shape.
    pub fn build(&self) -> Result<TriMesh, ShapeError> {
        let parts = match self {
            Self::Mug(p) => p.parts()?,
            Self::Cup(p) => p.parts()?,
            Self::Bowl(p) => p.parts()?,
            Self::Bottle(p) => p.parts()?,
            Self::CylinderBottle(p) => p.parts()?,
            Self::Knife(p) => p.parts()?,
            Self::Hammer(p) => p.parts()?,
            Self::Fryingpan(p) => p.parts()?,
            Self::Spatula(p) => p.parts()?,
            Self::TriggerSprayer(p) => p.parts()?,
            Self::Pen(p) => p.parts()?,
        };
        let names = self.category().parts();
        debug_assert_eq!(parts.len(), names.len());
        let mut mesh = TriMesh::default();
        for (part, name) in parts.iter().zip(names) {
            mesh.append_part(part, name);
        }
        center_bounds(&mut mesh);
        Ok(mesh)
    }
}

// ---------------------------------------------------------------------------------------
// Shared pieces

/// A thick-walled vessel of revolution (mug, cup, pan): straight, possibly flared wall.
struct Vessel {
    height: f32,
    r_bottom: f32,
    r_top: f32,
    wall: f32,
    bottom: f32,
    fillet: f32,
}

impl Vessel {
    fn validate(&self) -> Result<(), ShapeError> {
        positive(&[
            ("height", self.height),
            ("bottom radius", self.r_bottom),
            ("top radius", self.r_top),
            ("wall", self.wall),
            ("bottom thickness", self.bottom),
            ("fillet", self.fillet),
        ])?;
        require(
            self.wall * 3.0 < self.r_bottom.min(self.r_top),
            "wall",
            "must be under a third of the radius",
        )?;
        require(
            self.bottom * 3.0 < self.height,
            "bottom thickness",
            "must be under a third of the height",
        )?;
        require(
            self.fillet < (self.r_bottom - self.wall) * 0.5 && self.fillet < self.height * 0.3,
            "fillet",
            "must be under half the inner bottom radius and a third of the height",
        )
    }

    /// Outer radius at height `y`.
    fn r_out(&self, y: f32) -> f32 {
        self.r_bottom + (self.r_top - self.r_bottom) * y / self.height
    }

    /// Outward normal of the outer wall in the (r, y) plane.
    fn wall_normal(&self) -> (f32, f32) {
        let slope = (self.r_top - self.r_bottom) / self.height;
        let n = (1.0 + slope * slope).sqrt();
        (1.0 / n, -slope / n)
    }

    /// Profile from the bottom centre, out along the base, up the outer wall, over a round
    /// rim, down the inner wall and in along the inner bottom.
    fn mesh(&self) -> Result<TriMesh, ShapeError> {
        self.validate()?;
        let (w, f) = (self.wall, self.fillet);
        let mut p = vec![[0.0, 0.0]];
        // Outer bottom edge, a quadratic blend into the wall.
        let a = [self.r_bottom - f, 0.0];
        let c = [self.r_out(f), f];
        for k in 0..=4 {
            let t = k as f32 / 4.0;
            let u = 1.0 - t;
            p.push([
                u * u * a[0] + 2.0 * u * t * self.r_bottom + t * t * c[0],
                u * u * a[1] + t * t * c[1],
            ]);
        }
        // Rim: a half circle of the wall's thickness.
        let (rx, ry) = (self.r_out(self.height) - w / 2.0, self.height - w / 2.0);
        for k in 0..=6 {
            let t = PI * k as f32 / 6.0;
            p.push([rx + w / 2.0 * t.cos(), ry + w / 2.0 * t.sin()]);
        }
        // Inner wall down to a filleted inner bottom.
        let fi = (1.5 * w).min(self.height * 0.2);
        let yb = self.bottom;
        let corner = [self.r_out(yb) - w, yb];
        let start = [self.r_out(yb + fi) - w, yb + fi];
        let end = [corner[0] - fi, yb];
        for k in 0..=4 {
            let t = k as f32 / 4.0;
            let u = 1.0 - t;
            p.push([
                u * u * start[0] + 2.0 * u * t * corner[0] + t * t * end[0],
                u * u * start[1] + 2.0 * u * t * corner[1] + t * t * end[1],
            ]);
        }
        p.push([0.0, yb]);
        revolve(&p, SEGMENTS)
    }
}

/// A capped cylinder along y from `y0` to `y1` with bevelled rims.
fn cylinder_y(r: f32, y0: f32, y1: f32, bevel: f32, segments: u32) -> Result<TriMesh, ShapeError> {
    positive(&[("cylinder radius", r), ("cylinder length", y1 - y0)])?;
    require(
        bevel >= 0.0 && bevel < r.min((y1 - y0) / 2.0),
        "bevel",
        "must be under the radius and half the length",
    )?;
    let profile: Vec<[f32; 2]> = if bevel > 0.0 {
        vec![
            [0.0, y0],
            [r - bevel, y0],
            [r, y0 + bevel],
            [r, y1 - bevel],
            [r - bevel, y1],
            [0.0, y1],
        ]
    } else {
        vec![[0.0, y0], [r, y0], [r, y1], [0.0, y1]]
    };
    revolve(&profile, segments)
}

/// Turns a part built along +y into one along +x (a rotation, so winding is kept).
fn along_x(mesh: &TriMesh) -> TriMesh {
    transformed(mesh, Affine3A::from_rotation_z(-FRAC_PI_2))
}

/// A quadratic Bézier in the plane, `n` + 1 points.
fn quad2(a: [f32; 2], c: [f32; 2], b: [f32; 2], n: usize) -> Vec<[f32; 2]> {
    (0..=n)
        .map(|k| {
            let t = k as f32 / n as f32;
            let u = 1.0 - t;
            [
                u * u * a[0] + 2.0 * u * t * c[0] + t * t * b[0],
                u * u * a[1] + 2.0 * u * t * c[1] + t * t * b[1],
            ]
        })
        .collect()
}

// ---------------------------------------------------------------------------------------
// Mug

/// A mug: a thick-walled body with a round rim and a D-shaped handle whose capped ends
/// sink into the middle of the wall.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MugParams {
    /// Outer height, m (0.085–0.105).
    pub height: f32,
    /// Outer radius at the rim, m (0.038–0.046).
    pub radius_top: f32,
    /// Outer radius at the base, m (0.85–1.0 × the rim's).
    pub radius_bottom: f32,
    /// Wall thickness, m (0.003–0.005).
    pub wall: f32,
    /// Bottom thickness, m (0.005–0.009).
    pub bottom: f32,
    /// Height of the handle's upper attachment below the rim, m (0.012–0.02).
    pub handle_top_gap: f32,
    /// Height of the handle's lower attachment above the base, m (0.015–0.025).
    pub handle_bottom_gap: f32,
    /// How far the handle reaches out from the wall, m (0.022–0.032).
    pub handle_reach: f32,
    /// Handle half-width across (along z), m (0.005–0.008).
    pub handle_half_width: f32,
    /// Handle half-thickness in its plane, m (0.003–0.0045).
    pub handle_half_thickness: f32,
    /// Shape exponent of the handle's outline (1 = half ellipse, smaller = squarer;
    /// 0.6–1.0).
    pub handle_squareness: f32,
}

impl MugParams {
    fn sample(rng: &mut ChaCha8Rng) -> Self {
        let radius_top = uniform(rng, 0.038, 0.046);
        Self {
            height: uniform(rng, 0.085, 0.105),
            radius_top,
            radius_bottom: radius_top * uniform(rng, 0.85, 1.0),
            wall: uniform(rng, 0.003, 0.005),
            bottom: uniform(rng, 0.005, 0.009),
            handle_top_gap: uniform(rng, 0.012, 0.02),
            handle_bottom_gap: uniform(rng, 0.015, 0.025),
            handle_reach: uniform(rng, 0.022, 0.032),
            handle_half_width: uniform(rng, 0.005, 0.008),
            handle_half_thickness: uniform(rng, 0.003, 0.0045),
            handle_squareness: uniform(rng, 0.6, 1.0),
        }
    }

    fn parts(&self) -> Result<Vec<TriMesh>, ShapeError> {
        let vessel = Vessel {
            height: self.height,
            r_bottom: self.radius_bottom,
            r_top: self.radius_top,
            wall: self.wall,
            bottom: self.bottom,
            fillet: 0.003,
        };
        let body = vessel.mesh()?;
        positive(&[
            ("handle reach", self.handle_reach),
            ("handle half-width", self.handle_half_width),
            ("handle half-thickness", self.handle_half_thickness),
            ("handle squareness", self.handle_squareness),
        ])?;
        let (y_top, y_bot) = (self.height - self.handle_top_gap, self.handle_bottom_gap);
        require(
            y_bot + self.handle_half_thickness < y_top - self.handle_half_thickness
                && y_top + self.handle_half_thickness < self.height,
            "handle attachment",
            "the handle ends must fit between base and rim",
        )?;
        // A handle end's cap is a disc centred mid-wall; its rim bulges out of the curved
        // wall by about w²/2r, so the half-width must stay well inside the wall.
        require(
            self.handle_half_width < self.radius_bottom * 0.5,
            "handle half-width",
            "must be under half the body radius",
        )?;
        // The handle leaves the wall along its normal (horizontal for a straight wall), so
        // the capped ends lie inside the wall thickness, not in the cavity.
        let path: Vec<Vec3> = (0..=TUBE_SAMPLES)
            .map(|i| {
                let t = i as f32 / TUBE_SAMPLES as f32;
                let y = y_top + (y_bot - y_top) * (1.0 - (PI * t).cos()) / 2.0;
                let x = vessel.r_out(y) - self.wall / 2.0
                    + self.handle_reach * (PI * t).sin().max(0.0).powf(self.handle_squareness);
                Vec3::new(x, y, 0.0)
            })
            .collect();
        let handle = sweep_tube(&Tube {
            path,
            section: Section {
                half_width: self.handle_half_width,
                half_height: self.handle_half_thickness,
            },
            scales: Vec::new(),
            normal_hint: Vec3::Z,
            sides: TUBE_SIDES,
            ends: TubeEnds::Capped,
        })?;
        Ok(vec![body, handle])
    }
}

// ---------------------------------------------------------------------------------------
// Cup

/// A cup or tumbler: a tapered thick-walled body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CupParams {
    /// Outer height, m (0.09–0.13).
    pub height: f32,
    /// Outer radius at the rim, m (0.035–0.045).
    pub radius_top: f32,
    /// Outer radius at the base, m (0.65–0.9 × the rim's).
    pub radius_bottom: f32,
    /// Wall thickness, m (0.002–0.004).
    pub wall: f32,
    /// Bottom thickness, m (0.004–0.01).
    pub bottom: f32,
}

impl CupParams {
    fn sample(rng: &mut ChaCha8Rng) -> Self {
        let radius_top = uniform(rng, 0.035, 0.045);
        Self {
            height: uniform(rng, 0.09, 0.13),
            radius_top,
            radius_bottom: radius_top * uniform(rng, 0.65, 0.9),
            wall: uniform(rng, 0.002, 0.004),
            bottom: uniform(rng, 0.004, 0.01),
        }
    }

    fn parts(&self) -> Result<Vec<TriMesh>, ShapeError> {
        let body = Vessel {
            height: self.height,
            r_bottom: self.radius_bottom,
            r_top: self.radius_top,
            wall: self.wall,
            bottom: self.bottom,
            fillet: 0.003,
        }
        .mesh()?;
        Ok(vec![body])
    }
}

// ---------------------------------------------------------------------------------------
// Bowl

/// A bowl: elliptic walls of constant thickness on a solid foot ring.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BowlParams {
    /// Outer radius at the rim, m (0.06–0.085).
    pub radius: f32,
    /// Height of the rim above the base, m (0.05–0.075).
    pub height: f32,
    /// Wall thickness, m (0.003–0.006).
    pub wall: f32,
    /// Foot radius, m (0.35–0.5 × the rim's).
    pub foot_radius: f32,
    /// Foot height, m (0.005–0.01).
    pub foot_height: f32,
}

impl BowlParams {
    fn sample(rng: &mut ChaCha8Rng) -> Self {
        let radius = uniform(rng, 0.06, 0.085);
        Self {
            radius,
            height: uniform(rng, 0.05, 0.075),
            wall: uniform(rng, 0.003, 0.006),
            foot_radius: radius * uniform(rng, 0.35, 0.5),
            foot_height: uniform(rng, 0.005, 0.01),
        }
    }

    fn parts(&self) -> Result<Vec<TriMesh>, ShapeError> {
        let (r, h, w, rf, hf) = (
            self.radius,
            self.height,
            self.wall,
            self.foot_radius,
            self.foot_height,
        );
        positive(&[
            ("radius", r),
            ("height", h),
            ("wall", w),
            ("foot radius", rf),
            ("foot height", hf),
        ])?;
        require(
            rf < r * 0.8,
            "foot radius",
            "must be under 0.8 × the rim radius",
        )?;
        require(
            hf + 2.0 * w < h * 0.5,
            "foot height",
            "foot and wall must be under half the height",
        )?;
        require(w < r * 0.2, "wall", "must be under a fifth of the radius")?;
        let bevel = (0.3 * hf).min(0.0015);
        // Outer ellipse centred (0, h) with radii (r, h - hf), from the foot to the rim.
        let outer = |phi: f32| [r * phi.sin(), h - (h - hf) * phi.cos()];
        let inner = |phi: f32| [(r - w) * phi.sin(), h - (h - hf - w) * phi.cos()];
        let phi0 = (rf / r).asin();
        let mut p = vec![[0.0, 0.0], [rf - bevel, 0.0], [rf, bevel]];
        let steps = 16;
        for k in 0..=steps {
            p.push(outer(phi0 + (FRAC_PI_2 - phi0) * k as f32 / steps as f32));
        }
        // Round rim over the wall, without repeating its end points.
        for k in 1..6 {
            let t = PI * k as f32 / 6.0;
            p.push([r - w / 2.0 + w / 2.0 * t.cos(), h + w / 2.0 * t.sin()]);
        }
        for k in (1..=steps).rev() {
            p.push(inner(FRAC_PI_2 * k as f32 / steps as f32));
        }
        p.push([0.0, hf + w]);
        Ok(vec![revolve(&p, SEGMENTS)?])
    }
}

// ---------------------------------------------------------------------------------------
// Bottle

/// A bottle: a body with a cosine shoulder, a cylindrical neck and a screw cap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct BottleParams {
    /// Body radius, m (0.028–0.04).
    pub radius: f32,
    /// Height of the straight body, m (0.11–0.18).
    pub body_height: f32,
    /// Height of the shoulder, m (0.03–0.05).
    pub shoulder_height: f32,
    /// Neck radius, m (0.011–0.015).
    pub neck_radius: f32,
    /// Neck length above the shoulder, m (0.02–0.04).
    pub neck_length: f32,
    /// Cap radius beyond the neck's, m (0.0015–0.003).
    pub cap_extra: f32,
    /// Cap height, m (0.45–0.7 × the neck length).
    pub cap_height: f32,
}

impl BottleParams {
    fn sample(rng: &mut ChaCha8Rng) -> Self {
        let neck_length = uniform(rng, 0.02, 0.04);
        Self {
            radius: uniform(rng, 0.028, 0.04),
            body_height: uniform(rng, 0.11, 0.18),
            shoulder_height: uniform(rng, 0.03, 0.05),
            neck_radius: uniform(rng, 0.011, 0.015),
            neck_length,
            cap_extra: uniform(rng, 0.0015, 0.003),
            cap_height: neck_length * uniform(rng, 0.45, 0.7),
        }
    }

    fn parts(&self) -> Result<Vec<TriMesh>, ShapeError> {
        let (r, hb, hs, rn, ln) = (
            self.radius,
            self.body_height,
            self.shoulder_height,
            self.neck_radius,
            self.neck_length,
        );
        positive(&[
            ("radius", r),
            ("body height", hb),
            ("shoulder height", hs),
            ("neck radius", rn),
            ("neck length", ln),
            ("cap extra", self.cap_extra),
            ("cap height", self.cap_height),
        ])?;
        require(
            rn + 0.003 < r,
            "neck radius",
            "must be under the body radius",
        )?;
        require(hb > 0.02, "body height", "must exceed 2 cm")?;
        require(
            self.cap_height < ln && self.cap_height > 0.004,
            "cap height",
            "must lie between 4 mm and the neck length",
        )?;
        let fillet = 0.004;
        let top = hb + hs;
        // The shoulder ends a little wider than the neck: a visible step at the junction.
        let r_end = rn + 0.0015;
        let mut p = vec![[0.0, 0.0]];
        p.extend(quad2([r - fillet, 0.0], [r, 0.0], [r, fillet], 4));
        for k in 0..=12 {
            let s = k as f32 / 12.0;
            p.push([
                r_end + (r - r_end) * (1.0 + (PI * s).cos()) / 2.0,
                hb + hs * s,
            ]);
        }
        p.push([0.0, top]);
        let body = revolve(&p, SEGMENTS)?;
        let neck_top = top + ln;
        let neck = cylinder_y(rn, top - 0.004, neck_top, 0.0, SEGMENTS)?;
        let cap = cylinder_y(
            rn + self.cap_extra,
            neck_top + 0.002 - self.cap_height,
            neck_top + 0.002,
            0.001,
            SEGMENTS,
        )?;
        Ok(vec![body, neck, cap])
    }
}

// ---------------------------------------------------------------------------------------
// Cylinder bottle

/// A straight cylindrical bottle or jar with a wider cap over its top.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CylinderBottleParams {
    /// Body radius, m (0.025–0.04).
    pub radius: f32,
    /// Body height, m (0.09–0.18).
    pub height: f32,
    /// Cap radius, m (1.02–1.06 × the body's).
    pub cap_radius: f32,
    /// Cap height, m (0.02–0.035).
    pub cap_height: f32,
}

impl CylinderBottleParams {
    fn sample(rng: &mut ChaCha8Rng) -> Self {
        let radius = uniform(rng, 0.025, 0.04);
        Self {
            radius,
            height: uniform(rng, 0.09, 0.18),
            cap_radius: radius * uniform(rng, 1.02, 1.06),
            cap_height: uniform(rng, 0.02, 0.035),
        }
    }

    fn parts(&self) -> Result<Vec<TriMesh>, ShapeError> {
        positive(&[
            ("radius", self.radius),
            ("height", self.height),
            ("cap radius", self.cap_radius),
            ("cap height", self.cap_height),
        ])?;
        require(
            self.cap_radius > self.radius,
            "cap radius",
            "must exceed the body radius",
        )?;
        require(self.cap_height > 0.008, "cap height", "must exceed 8 mm")?;
        let (r, h, f) = (self.radius, self.height, 0.004);
        require(h > 4.0 * f, "height", "must exceed 16 mm")?;
        let mut p = vec![[0.0, 0.0]];
        p.extend(quad2([r - f, 0.0], [r, 0.0], [r, f], 4));
        p.extend(quad2([r, h - f], [r, h], [r - f, h], 4));
        p.push([0.0, h]);
        let body = revolve(&p, SEGMENTS)?;
        // The cap covers the top 6 mm of the body (the body's top is hidden inside it).
        let y0 = h - 0.006;
        let cap = cylinder_y(self.cap_radius, y0, y0 + self.cap_height, 0.0015, SEGMENTS)?;
        Ok(vec![body, cap])
    }
}

// ---------------------------------------------------------------------------------------
// Knife

/// A kitchen knife along +x, blade in the x-y plane with the edge down (−y), the handle
/// at −x; the blade's tang runs inside the handle.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KnifeParams {
    /// Blade length from the heel to the tip, m (0.11–0.18).
    pub blade_length: f32,
    /// Blade height at the heel, m (0.02–0.035).
    pub blade_height: f32,
    /// Blade thickness, m (0.0015–0.0025).
    pub blade_thickness: f32,
    /// Exponent of the edge's rise to the tip (1.6–3.5; larger = straighter edge, later
    /// belly).
    pub edge_curve: f32,
    /// Drop of the spine at the tip, as a fraction of the blade height (0.05–0.3).
    pub tip_drop: f32,
    /// Handle length, m (0.09–0.12).
    pub handle_length: f32,
    /// Handle height (along y), m (0.016–0.022).
    pub handle_height: f32,
    /// Handle thickness (along z), m (0.012–0.018).
    pub handle_thickness: f32,
}

impl KnifeParams {
    fn sample(rng: &mut ChaCha8Rng) -> Self {
        Self {
            blade_length: uniform(rng, 0.11, 0.18),
            blade_height: uniform(rng, 0.02, 0.035),
            blade_thickness: uniform(rng, 0.0015, 0.0025),
            edge_curve: uniform(rng, 1.6, 3.5),
            tip_drop: uniform(rng, 0.05, 0.3),
            handle_length: uniform(rng, 0.09, 0.12),
            handle_height: uniform(rng, 0.016, 0.022),
            handle_thickness: uniform(rng, 0.012, 0.018),
        }
    }

    fn parts(&self) -> Result<Vec<TriMesh>, ShapeError> {
        let (lb, hb, tb) = (self.blade_length, self.blade_height, self.blade_thickness);
        let (lh, hh, th) = (
            self.handle_length,
            self.handle_height,
            self.handle_thickness,
        );
        positive(&[
            ("blade length", lb),
            ("blade height", hb),
            ("blade thickness", tb),
            ("edge curve", self.edge_curve),
            ("handle length", lh),
            ("handle height", hh),
            ("handle thickness", th),
        ])?;
        require(
            (0.0..0.9).contains(&self.tip_drop),
            "tip drop",
            "must lie in [0, 0.9)",
        )?;
        require(
            tb * 3.0 < th,
            "blade thickness",
            "must be under a third of the handle's",
        )?;
        require(hh > 0.008, "handle height", "must exceed 8 mm")?;
        // Spine 2 mm under the handle's top; tang of 0.6 × the handle's height.
        let spine = hh / 2.0 - 0.002;
        let tang_half = 0.3 * hh;
        require(
            hb > spine + tang_half,
            "blade height",
            "must exceed the handle's",
        )?;
        let tang = 0.7 * lh;
        let drop = self.tip_drop * hb;
        let edge = |x: f32| spine - hb + (hb - drop) * (x / lb).powf(self.edge_curve);
        let back = |x: f32| spine - drop * ((x / lb - 0.6) / 0.4).max(0.0).powi(2);
        let n = 20;
        let mut outline = vec![[-tang, -tang_half], [0.0, -tang_half], [0.0, spine - hb]];
        outline.extend((1..=n).map(|k| {
            let x = lb * k as f32 / n as f32;
            [x, edge(x)]
        }));
        outline.extend((0..n).rev().map(|k| {
            let x = lb * k as f32 / n as f32;
            [x, back(x)]
        }));
        outline.extend([[0.0, tang_half], [-tang, tang_half]]);
        let blade = extrude(&outline, -tb / 2.0, tb / 2.0)?;
        let handle = translated(
            &rounded_box(
                Vec3::new(lh / 2.0, hh / 2.0, th / 2.0),
                Edges::Round {
                    radius: 0.4 * hh.min(th) / 2.0,
                    segments: 3,
                },
            )?,
            Vec3::new(-lh / 2.0 + 0.004, 0.0, 0.0),
        );
        Ok(vec![blade, handle])
    }
}

// ---------------------------------------------------------------------------------------
// Hammer

/// A claw hammer standing on its handle (along +y); the head runs along x with the
/// striking face at +x and the claw curving down at −x.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct HammerParams {
    /// Handle length, m (0.26–0.33).
    pub handle_length: f32,
    /// Handle width (along x), m (0.024–0.03).
    pub handle_width: f32,
    /// Handle depth (along z), m (0.017–0.022).
    pub handle_depth: f32,
    /// Head height (along y), m (0.022–0.03).
    pub head_size: f32,
    /// Head half-depth beyond the handle's (along z), m (0.002–0.004).
    pub head_extra_depth: f32,
    /// Head reach from the handle towards the face (+x), m (0.015–0.03 beyond the handle).
    pub face_reach: f32,
    /// Striking face length, m (0.012–0.02).
    pub face_length: f32,
    /// Claw length, m (0.04–0.06).
    pub claw_length: f32,
}

impl HammerParams {
    fn sample(rng: &mut ChaCha8Rng) -> Self {
        Self {
            handle_length: uniform(rng, 0.26, 0.33),
            handle_width: uniform(rng, 0.024, 0.03),
            handle_depth: uniform(rng, 0.017, 0.022),
            head_size: uniform(rng, 0.022, 0.03),
            head_extra_depth: uniform(rng, 0.002, 0.004),
            face_reach: uniform(rng, 0.015, 0.03),
            face_length: uniform(rng, 0.012, 0.02),
            claw_length: uniform(rng, 0.04, 0.06),
        }
    }

    fn parts(&self) -> Result<Vec<TriMesh>, ShapeError> {
        let (lh, wx, wz, s) = (
            self.handle_length,
            self.handle_width,
            self.handle_depth,
            self.head_size,
        );
        positive(&[
            ("handle length", lh),
            ("handle width", wx),
            ("handle depth", wz),
            ("head size", s),
            ("head extra depth", self.head_extra_depth),
            ("face reach", self.face_reach),
            ("face length", self.face_length),
            ("claw length", self.claw_length),
        ])?;
        require(
            lh > 2.0 * s,
            "handle length",
            "must exceed twice the head size",
        )?;
        require(self.face_length > 0.005, "face length", "must exceed 5 mm")?;
        let handle = translated(
            &rounded_box(
                Vec3::new(wx / 2.0, lh / 2.0, wz / 2.0),
                Edges::Round {
                    radius: 0.45 * wx.min(wz) / 2.0,
                    segments: 3,
                },
            )?,
            Vec3::new(0.0, lh / 2.0, 0.0),
        );
        // Head in its own frame (centre of its box section at y = 0), then lifted so the
        // handle's top is buried 0.9 of the head's height.
        let hz = wz / 2.0 + self.head_extra_depth;
        let (a, b) = (wx / 2.0 + 0.006, wx / 2.0 + self.face_reach);
        let body = translated(
            &rounded_box(
                Vec3::new(f32::midpoint(a, b), s / 2.0, hz),
                Edges::Bevel { size: 0.002 },
            )?,
            Vec3::new((b - a) / 2.0, 0.0, 0.0),
        );
        let rf = 0.55 * s;
        let face = translated(
            &along_x(&cylinder_y(rf, 0.0, self.face_length, 0.0015, SEGMENTS)?),
            Vec3::new(b - 0.005, 0.0, 0.0),
        );
        // Claw: a tapering wedge curving down to a point, y measured in head sizes.
        let x0 = -a + 0.005;
        let n = 12;
        let mut outline = Vec::with_capacity(2 * n + 1);
        for k in 0..=n {
            let t = k as f32 / n as f32;
            outline.push([x0 - self.claw_length * t, s * (0.45 - 1.45 * t * t)]);
        }
        for k in (0..n).rev() {
            let t = k as f32 / n as f32;
            outline.push([x0 - self.claw_length * t, s * (-0.45 - 0.55 * t.powf(1.5))]);
        }
        let claw = extrude(&outline, -0.8 * hz, 0.8 * hz)?;
        let head = translated(
            &merge(&[body, face, claw]),
            Vec3::new(0.0, lh - 0.4 * s, 0.0),
        );
        Ok(vec![head, handle])
    }
}

// ---------------------------------------------------------------------------------------
// Frying pan

/// A frying pan: a shallow flared vessel and a long handle leaving the wall along its
/// normal, then rising outwards (+x).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FryingpanParams {
    /// Outer radius at the rim, m (0.1–0.14).
    pub radius: f32,
    /// Depth, m (0.035–0.055).
    pub height: f32,
    /// Flare: how much narrower the base is, as a fraction of the depth (0.5–0.9).
    pub flare: f32,
    /// Wall thickness, m (0.003–0.005).
    pub wall: f32,
    /// Bottom thickness, m (0.004–0.007).
    pub bottom: f32,
    /// Handle length beyond the wall, m (0.15–0.2).
    pub handle_length: f32,
    /// Handle rise above the horizontal, degrees (5–15).
    pub handle_angle_deg: f32,
    /// Height of the handle's attachment, as a fraction of the depth (0.5–0.65).
    pub handle_attach: f32,
    /// Handle half-width (along z), m (0.01–0.013).
    pub handle_half_width: f32,
    /// Handle half-thickness, m (0.005–0.007).
    pub handle_half_thickness: f32,
}

impl FryingpanParams {
    fn sample(rng: &mut ChaCha8Rng) -> Self {
        Self {
            radius: uniform(rng, 0.1, 0.14),
            height: uniform(rng, 0.035, 0.055),
            flare: uniform(rng, 0.5, 0.9),
            wall: uniform(rng, 0.003, 0.005),
            bottom: uniform(rng, 0.004, 0.007),
            handle_length: uniform(rng, 0.15, 0.2),
            handle_angle_deg: uniform(rng, 5.0, 15.0),
            handle_attach: uniform(rng, 0.5, 0.65),
            handle_half_width: uniform(rng, 0.01, 0.013),
            handle_half_thickness: uniform(rng, 0.005, 0.007),
        }
    }

    fn parts(&self) -> Result<Vec<TriMesh>, ShapeError> {
        require(
            (0.0..=1.5).contains(&self.flare),
            "flare",
            "must lie in [0, 1.5]",
        )?;
        require(
            (0.2..=0.85).contains(&self.handle_attach),
            "handle attach",
            "must lie in [0.2, 0.85]",
        )?;
        require(
            (-30.0..=60.0).contains(&self.handle_angle_deg),
            "handle angle",
            "must lie in [-30, 60] degrees",
        )?;
        positive(&[
            ("handle length", self.handle_length),
            ("handle half-width", self.handle_half_width),
            ("handle half-thickness", self.handle_half_thickness),
        ])?;
        let vessel = Vessel {
            height: self.height,
            r_bottom: self.radius - self.flare * self.height,
            r_top: self.radius,
            wall: self.wall,
            bottom: self.bottom,
            fillet: 0.25 * self.height,
        };
        let body = vessel.mesh()?;
        let y = self.height * self.handle_attach;
        require(
            y + self.handle_half_thickness < self.height
                && y - self.handle_half_thickness > vessel.fillet
                && self.handle_half_width < self.radius * 0.2,
            "handle section",
            "must fit on the straight wall, below the rim",
        )?;
        let (nx, ny) = vessel.wall_normal();
        let normal = Vec3::new(nx, ny, 0.0);
        // Start mid-wall (the cap lies in the wall), leave along the wall's normal, then
        // bend into the handle's direction.
        // The wall is `wall` thick horizontally, `wall · nx` along its normal.
        let half = self.wall * nx / 2.0;
        let p0 = Vec3::new(vessel.r_out(y) - half * nx, y - half * ny, 0.0);
        let angle = self.handle_angle_deg.to_radians();
        let dir = Vec3::new(angle.cos(), angle.sin(), 0.0);
        let p3 = Vec3::new(vessel.r_out(y), y, 0.0) + dir * self.handle_length;
        let path = bezier(
            p0,
            p0 + normal * 0.02,
            p3 - dir * (0.6 * self.handle_length),
            p3,
            TUBE_SAMPLES,
        );
        let scales = (0..path.len())
            .map(|i| 1.0 + 0.2 * i as f32 / (path.len() - 1) as f32)
            .collect();
        let handle = sweep_tube(&Tube {
            path,
            section: Section {
                half_width: self.handle_half_width,
                half_height: self.handle_half_thickness,
            },
            scales,
            normal_hint: Vec3::Z,
            sides: TUBE_SIDES,
            ends: TubeEnds::Capped,
        })?;
        Ok(vec![body, handle])
    }
}

// ---------------------------------------------------------------------------------------
// Spatula

/// A kitchen spatula (turner) lying flat along +x: a thin flared blade with rounded front
/// corners on a narrow neck that runs into the handle at −x.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpatulaParams {
    /// Blade length, m (0.08–0.11).
    pub blade_length: f32,
    /// Blade width at the back, m (0.05–0.065).
    pub blade_width_back: f32,
    /// Blade width at the front, m (0.07–0.09).
    pub blade_width_front: f32,
    /// Blade thickness, m (0.0015–0.0025).
    pub blade_thickness: f32,
    /// Neck length (half of it inside the handle), m (0.05–0.07).
    pub neck_length: f32,
    /// Neck half-width, m (0.005–0.007).
    pub neck_half_width: f32,
    /// Handle length, m (0.11–0.15).
    pub handle_length: f32,
    /// Handle width (along z), m (0.02–0.026).
    pub handle_width: f32,
    /// Handle thickness (along y), m (0.012–0.016).
    pub handle_thickness: f32,
}

impl SpatulaParams {
    fn sample(rng: &mut ChaCha8Rng) -> Self {
        Self {
            blade_length: uniform(rng, 0.08, 0.11),
            blade_width_back: uniform(rng, 0.05, 0.065),
            blade_width_front: uniform(rng, 0.07, 0.09),
            blade_thickness: uniform(rng, 0.0015, 0.0025),
            neck_length: uniform(rng, 0.05, 0.07),
            neck_half_width: uniform(rng, 0.005, 0.007),
            handle_length: uniform(rng, 0.11, 0.15),
            handle_width: uniform(rng, 0.02, 0.026),
            handle_thickness: uniform(rng, 0.012, 0.016),
        }
    }

    fn parts(&self) -> Result<Vec<TriMesh>, ShapeError> {
        let (lb, w0, w1, t) = (
            self.blade_length,
            self.blade_width_back,
            self.blade_width_front,
            self.blade_thickness,
        );
        let (ln, wn) = (self.neck_length, self.neck_half_width);
        let (lh, hw, ht) = (
            self.handle_length,
            self.handle_width / 2.0,
            self.handle_thickness / 2.0,
        );
        positive(&[
            ("blade length", lb),
            ("blade width back", w0),
            ("blade width front", w1),
            ("blade thickness", t),
            ("neck length", ln),
            ("neck half-width", wn),
            ("handle length", lh),
            ("handle width", hw),
            ("handle thickness", ht),
        ])?;
        let corner = 0.01f32.min(w1 / 4.0);
        require(
            lb * 0.2 + corner < lb - corner,
            "blade length",
            "too short for its corners",
        )?;
        require(
            w0 / 2.0 > wn,
            "blade width back",
            "must exceed the neck's width",
        )?;
        let round = 0.3 * hw.min(ht);
        require(
            wn < hw - round && t / 2.0 < ht - round,
            "neck half-width",
            "the neck must fit inside the handle's end face",
        )?;
        require(lh > ln, "handle length", "must exceed the neck length")?;
        let mut outline = vec![[-ln, -wn], [0.0, -wn], [lb * 0.2, -w0 / 2.0]];
        let arc = |cx: f32, cy: f32, from: f32| -> Vec<[f32; 2]> {
            (0..=4)
                .map(|k| {
                    let a = from + FRAC_PI_2 * k as f32 / 4.0;
                    [cx + corner * a.cos(), cy + corner * a.sin()]
                })
                .collect()
        };
        outline.extend(arc(lb - corner, -w1 / 2.0 + corner, -FRAC_PI_2));
        outline.extend(arc(lb - corner, w1 / 2.0 - corner, 0.0));
        outline.extend([[lb * 0.2, w0 / 2.0], [0.0, wn], [-ln, wn]]);
        // Built in x-y, laid flat: rotating +90° about x sends the thickness (z) to −y.
        let blade = transformed(
            &extrude(&outline, -t / 2.0, t / 2.0)?,
            Affine3A::from_rotation_x(FRAC_PI_2),
        );
        let handle = translated(
            &rounded_box(
                Vec3::new(lh / 2.0, ht, hw),
                Edges::Round {
                    radius: round,
                    segments: 3,
                },
            )?,
            Vec3::new(-ln / 2.0 - lh / 2.0, 0.0, 0.0),
        );
        Ok(vec![blade, handle])
    }
}

// ---------------------------------------------------------------------------------------
// Trigger sprayer

/// A trigger spray bottle: an oval body with a shoulder, a screw collar (neck), a head
/// shroud reaching forward (+x), a nozzle at its front and a trigger hanging below it.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TriggerSprayerParams {
    /// Body radius along x, m (0.04–0.05).
    pub radius: f32,
    /// Depth of the oval body along z, as a fraction of its width (0.7–1.0).
    pub depth_ratio: f32,
    /// Height of the straight body, m (0.13–0.18).
    pub body_height: f32,
    /// Shoulder height, m (0.025–0.04).
    pub shoulder_height: f32,
    /// Bottle neck radius, m (0.013–0.016).
    pub neck_radius: f32,
    /// Collar radius beyond the neck's, m (0.002–0.004).
    pub collar_extra: f32,
    /// Collar height, m (0.03–0.04).
    pub collar_height: f32,
    /// Head reach forward from the axis, m (0.06–0.08).
    pub head_length: f32,
    /// Head height, m (0.045–0.055).
    pub head_height: f32,
    /// Head half-width (along z), m (0.013–0.017).
    pub head_half_width: f32,
    /// Height of the head's front underside above its base, m (0.006–0.012).
    pub head_front_lift: f32,
    /// Height of the head's front face, m (0.018–0.025).
    pub head_front_height: f32,
    /// Trigger length, as a fraction of the room below the head (0.75–1.0).
    pub trigger_reach: f32,
    /// Trigger width (along x), m (0.012–0.016).
    pub trigger_width: f32,
    /// Forward curl of the trigger's tip, m (0.005–0.012).
    pub trigger_curl: f32,
    /// Nozzle radius, m (0.004–0.006).
    pub nozzle_radius: f32,
    /// Nozzle length, m (0.008–0.014).
    pub nozzle_length: f32,
}

impl TriggerSprayerParams {
    fn sample(rng: &mut ChaCha8Rng) -> Self {
        Self {
            radius: uniform(rng, 0.04, 0.05),
            depth_ratio: uniform(rng, 0.7, 1.0),
            body_height: uniform(rng, 0.13, 0.18),
            shoulder_height: uniform(rng, 0.025, 0.04),
            neck_radius: uniform(rng, 0.013, 0.016),
            collar_extra: uniform(rng, 0.002, 0.004),
            collar_height: uniform(rng, 0.03, 0.04),
            head_length: uniform(rng, 0.06, 0.08),
            head_height: uniform(rng, 0.045, 0.055),
            head_half_width: uniform(rng, 0.013, 0.017),
            head_front_lift: uniform(rng, 0.006, 0.012),
            head_front_height: uniform(rng, 0.018, 0.025),
            trigger_reach: uniform(rng, 0.75, 1.0),
            trigger_width: uniform(rng, 0.012, 0.016),
            trigger_curl: uniform(rng, 0.005, 0.012),
            nozzle_radius: uniform(rng, 0.004, 0.006),
            nozzle_length: uniform(rng, 0.008, 0.014),
        }
    }

    fn parts(&self) -> Result<Vec<TriMesh>, ShapeError> {
        positive(&[
            ("radius", self.radius),
            ("body height", self.body_height),
            ("shoulder height", self.shoulder_height),
            ("neck radius", self.neck_radius),
            ("collar extra", self.collar_extra),
            ("collar height", self.collar_height),
            ("head length", self.head_length),
            ("head height", self.head_height),
            ("head half-width", self.head_half_width),
            ("head front lift", self.head_front_lift),
            ("head front height", self.head_front_height),
            ("trigger reach", self.trigger_reach),
            ("trigger width", self.trigger_width),
            ("trigger curl", self.trigger_curl),
            ("nozzle radius", self.nozzle_radius),
            ("nozzle length", self.nozzle_length),
        ])?;
        require(
            (0.3..=1.0).contains(&self.depth_ratio),
            "depth ratio",
            "must lie in [0.3, 1]",
        )?;
        let (r, hb, hs, rn) = (
            self.radius,
            self.body_height,
            self.shoulder_height,
            self.neck_radius,
        );
        let zs = self.depth_ratio;
        // The shoulder ends wide enough (in x) that after squashing z the top still holds
        // the round neck.
        let r_end = rn / zs + 0.001;
        require(
            r_end + 0.003 < r,
            "neck radius",
            "must be under the body's depth",
        )?;
        let top = hb + hs;
        let mut p = vec![[0.0, 0.0]];
        p.extend(quad2([r - 0.005, 0.0], [r, 0.0], [r, 0.005], 4));
        for k in 0..=12 {
            let s = k as f32 / 12.0;
            p.push([
                r_end + (r - r_end) * (1.0 + (PI * s).cos()) / 2.0,
                hb + hs * s,
            ]);
        }
        p.push([0.0, top]);
        let body = transformed(
            &revolve(&p, SEGMENTS)?,
            Affine3A::from_scale(Vec3::new(1.0, 1.0, zs)),
        );

        let rc = rn + self.collar_extra;
        let collar_bottom = top - 0.003;
        let collar_top = collar_bottom + self.collar_height;
        let neck = cylinder_y(rc, collar_bottom, collar_top, 0.001, SEGMENTS)?;

        // Head: a side outline in x-y (y from the head's base), extruded across z.
        let base = collar_top - 0.003;
        let (lf, hh) = (self.head_length, self.head_height);
        let (lift, front) = (self.head_front_lift, self.head_front_height);
        let rear = -(rc + 0.004);
        require(
            rc + 0.004 < lf * 0.45,
            "head length",
            "must reach well past the collar",
        )?;
        require(
            lift + front + 0.005 < hh,
            "head front height",
            "front must be under the head height",
        )?;
        let outline = [
            [rear, 0.0],
            [rc + 0.004, 0.0],
            [lf * 0.45, lift],
            [lf, lift],
            [lf, lift + front],
            [lf * 0.3, hh],
            [rear + 0.006, hh],
            [rear, hh - 0.01],
        ];
        let hw = self.head_half_width;
        let head = translated(&extrude(&outline, -hw, hw)?, Vec3::new(0.0, base, 0.0));

        // Nozzle: a short cylinder out of the head's front face.
        let rnz = self.nozzle_radius.min(front * 0.4);
        let nozzle = translated(
            &along_x(&cylinder_y(
                rnz,
                0.0,
                self.nozzle_length + 0.003,
                0.001,
                THIN_SEGMENTS,
            )?),
            Vec3::new(lf - 0.003, base + lift + front / 2.0, 0.0),
        );

        // Trigger: a lever sunk 4 mm into the head's underside, hanging in front of the
        // collar with its tip curling forwards, ending above the body's top.
        let curl = self.trigger_curl;
        let x_back = (lf * 0.45).max(rc + 0.008);
        let x_front = x_back + self.trigger_width;
        require(
            x_front < lf - 0.002,
            "trigger width",
            "the trigger must sit under the head",
        )?;
        let y_top = base + lift + 0.004;
        let room = y_top - (top + 0.004);
        require(
            room > 0.01,
            "collar height",
            "leaves no room for the trigger",
        )?;
        let length = room * self.trigger_reach.min(1.0);
        let n = 8;
        let mut trig = Vec::with_capacity(2 * n + 2);
        for k in 0..=n {
            let s = k as f32 / n as f32;
            trig.push([x_back + curl * s * s, y_top - length * s]);
        }
        for k in (0..=n).rev() {
            let s = k as f32 / n as f32;
            trig.push([
                x_front + curl * s * s - 0.4 * self.trigger_width * s,
                y_top - length * s,
            ]);
        }
        let tw = 0.45 * hw;
        let trigger = extrude(&trig, -tw, tw)?;
        Ok(vec![body, neck, head, trigger, nozzle])
    }
}

// ---------------------------------------------------------------------------------------
// Pen

/// A capped pen lying along +x: a barrel with a conical tip (+x end) hidden under a cap
/// that carries a clip on top (+y).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct PenParams {
    /// Barrel length including the tip, m (0.125–0.145).
    pub length: f32,
    /// Barrel radius, m (0.0042–0.0055).
    pub radius: f32,
    /// Length of the conical tip, m (0.012–0.02).
    pub tip_length: f32,
    /// Cap radius beyond the barrel's, m (0.0006–0.0012).
    pub cap_extra: f32,
    /// Cap length, m (0.045–0.06).
    pub cap_length: f32,
}

impl PenParams {
    fn sample(rng: &mut ChaCha8Rng) -> Self {
        Self {
            length: uniform(rng, 0.125, 0.145),
            radius: uniform(rng, 0.0042, 0.0055),
            tip_length: uniform(rng, 0.012, 0.02),
            cap_extra: uniform(rng, 0.0006, 0.0012),
            cap_length: uniform(rng, 0.045, 0.06),
        }
    }

    fn parts(&self) -> Result<Vec<TriMesh>, ShapeError> {
        let (l, r, tip) = (self.length, self.radius, self.tip_length);
        positive(&[
            ("length", l),
            ("radius", r),
            ("tip length", tip),
            ("cap extra", self.cap_extra),
            ("cap length", self.cap_length),
        ])?;
        require(r > 0.0015, "radius", "must exceed 1.5 mm")?;
        require(tip < l * 0.5, "tip length", "must be under half the length")?;
        require(
            self.cap_length > tip + 0.01 && self.cap_length < l * 0.8,
            "cap length",
            "must cover the tip and leave the barrel showing",
        )?;
        // Built along +y (the writing end up), then laid along +x.
        let barrel = revolve(
            &[
                [0.0, 0.0],
                [r * 0.7, 0.0],
                [r, 0.0015],
                [r, l - tip],
                [r * 0.45, l - tip * 0.25],
                [0.0005, l],
                [0.0, l],
            ],
            THIN_SEGMENTS,
        )?;
        let rc = r + self.cap_extra;
        let (c0, c1) = (l + 0.004 - self.cap_length, l + 0.004);
        let cap_body = revolve(
            &[
                [0.0, c0],
                [rc, c0],
                [rc, c1 - 0.004],
                [rc * 0.8, c1 - 0.0008],
                [rc * 0.5, c1],
                [0.0, c1],
            ],
            THIN_SEGMENTS,
        )?;
        // Clip on the −x side here, which becomes +y once laid along x; sunk 0.8 mm into
        // the cap so they overlap.
        let clip_len = 0.7 * self.cap_length;
        let clip = translated(
            &rounded_box(
                Vec3::new(0.001, clip_len / 2.0, 0.0015),
                Edges::Bevel { size: 0.0004 },
            )?,
            Vec3::new(-(rc + 0.0002), c1 - 0.004 - clip_len / 2.0, 0.0),
        );
        let cap = merge(&[cap_body, clip]);
        Ok(vec![along_x(&barrel), along_x(&cap)])
    }
}
