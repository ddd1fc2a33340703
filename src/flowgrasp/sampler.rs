//! Sampling grasps from a velocity field: the ODE `dx/dt = v(x, t | cond)` integrated from
//! noise `x_0 ~ N(0, I)` at `t = 0` to data at `t = 1` (rectified flow / flow matching), on
//! a uniform grid of `steps` steps, every state kept so the flow can be scrubbed.
//!
//! The integrators work on any [`VelocityField`] (the ONNX velocity net in
//! [`super::model`], or an analytic field in the tests) and take the whole batch of K grasps
//! per velocity call. Euler is the reference (what the model was trained to be sampled
//! with); midpoint and classic RK4 cost 2 and 4 velocity calls per step.

use std::convert::Infallible;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, StandardNormal};
use serde::{Deserialize, Serialize};

use super::frame::UpFrame;
use crate::hand::rotation::{from_6d, to_6d};
use crate::hand::{BlockKind, VectorLayout};

/// The ODE integrator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Solver {
    /// Explicit Euler, one velocity call per step (order 1; the reference).
    #[default]
    Euler,
    /// Explicit midpoint, two calls per step (order 2).
    Midpoint,
    /// Classic Runge–Kutta, four calls per step (order 4).
    Rk4,
}

impl Solver {
    /// Velocity calls per step.
    #[must_use]
    pub fn evaluations(self) -> usize {
        match self {
            Self::Euler => 1,
            Self::Midpoint => 2,
            Self::Rk4 => 4,
        }
    }

    /// Its name (`euler`, `midpoint`, `rk4`).
    #[must_use]
    pub fn name(self) -> &'static str {
        match self {
            Self::Euler => "euler",
            Self::Midpoint => "midpoint",
            Self::Rk4 => "rk4",
        }
    }
}

impl std::str::FromStr for Solver {
    type Err = String;

    fn from_str(s: &str) -> Result<Self, Self::Err> {
        match s.to_ascii_lowercase().as_str() {
            "euler" => Ok(Self::Euler),
            "midpoint" => Ok(Self::Midpoint),
            "rk4" => Ok(Self::Rk4),
            _ => Err(format!(
                "unknown solver `{s}` (expected euler, midpoint or rk4)"
            )),
        }
    }
}

/// How many grasps to draw and how to integrate them.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(default)]
pub struct SampleParams {
    /// Grasps K, drawn as one batch (default 20).
    pub k: usize,
    /// ODE steps over t ∈ [0, 1] (default 10).
    pub steps: usize,
    /// Integrator (default Euler).
    pub solver: Solver,
    /// Seed of the noise `x_0` (default 0).
    pub seed: u64,
}

impl Default for SampleParams {
    fn default() -> Self {
        Self {
            k: 20,
            steps: 10,
            solver: Solver::Euler,
            seed: 0,
        }
    }
}

/// A velocity field over a batch: `x` holds `batch` rows of `dims` values, row after row.
pub trait VelocityField {
    /// Why an evaluation failed.
    type Error;
    /// dx/dt at `x` and flow time `t` (one value per entry of `x`).
    ///
    /// # Errors
    /// Whatever the field's backend reports.
    fn velocity(&mut self, x: &[f32], t: f32) -> Result<Vec<f32>, Self::Error>;
}

/// A closure as a velocity field (for analytic fields).
pub struct FnField<F>(pub F);

impl<F: FnMut(&[f32], f32) -> Vec<f32>> VelocityField for FnField<F> {
    type Error = Infallible;
    fn velocity(&mut self, x: &[f32], t: f32) -> Result<Vec<f32>, Infallible> {
        Ok((self.0)(x, t))
    }
}

/// `a + h · b`, element-wise.
fn axpy(a: &[f32], h: f32, b: &[f32]) -> Vec<f32> {
    a.iter().zip(b).map(|(&a, &b)| h.mul_add(b, a)).collect()
}

/// Integrates from `x0` at t = 0 to t = 1 in `steps` uniform steps; returns the `steps + 1`
/// states (the first is `x0`). `steps = 0` returns `[x0]`.
///
/// # Errors
/// The first error of the field.
pub fn integrate<V: VelocityField>(
    field: &mut V,
    x0: Vec<f32>,
    steps: usize,
    solver: Solver,
) -> Result<Vec<Vec<f32>>, V::Error> {
    let mut states = Vec::with_capacity(steps + 1);
    states.push(x0);
    if steps == 0 {
        return Ok(states);
    }
    #[allow(clippy::cast_precision_loss)] // step counts are far below 2^24
    let h = 1.0 / steps as f32;
    for i in 0..steps {
        #[allow(clippy::cast_precision_loss)]
        let t = i as f32 * h;
        let x = &states[i];
        let next = match solver {
            Solver::Euler => axpy(x, h, &field.velocity(x, t)?),
            Solver::Midpoint => {
                let k1 = field.velocity(x, t)?;
                let k2 = field.velocity(&axpy(x, 0.5 * h, &k1), 0.5f32.mul_add(h, t))?;
                axpy(x, h, &k2)
            }
            Solver::Rk4 => {
                let k1 = field.velocity(x, t)?;
                let k2 = field.velocity(&axpy(x, 0.5 * h, &k1), 0.5f32.mul_add(h, t))?;
                let k3 = field.velocity(&axpy(x, 0.5 * h, &k2), 0.5f32.mul_add(h, t))?;
                let k4 = field.velocity(&axpy(x, h, &k3), t + h)?;
                x.iter()
                    .enumerate()
                    .map(|(j, &v)| {
                        (h / 6.0).mul_add(
                            2.0f32.mul_add(k3[j], 2.0f32.mul_add(k2[j], k1[j])) + k4[j],
                            v,
                        )
                    })
                    .collect()
            }
        };
        states.push(next);
    }
    Ok(states)
}

/// The noise `x_0`: `k × dims` draws of N(0, 1) from `ChaCha8Rng::seed_from_u64(seed)`, grasp
/// after grasp (so the first grasps of a larger K are the same).
#[must_use]
pub fn noise(k: usize, dims: usize, seed: u64) -> Vec<f32> {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    (0..k * dims)
        .map(|_| StandardNormal.sample(&mut rng))
        .collect()
}

/// A normalised grasp vector (the model's `x`) → physical units in the object frame:
/// the layout's [`VectorLayout::denormalise`], `centre` added to the translation, the 6D
/// rotation re-orthonormalised (Gram–Schmidt, as the hand poses it).
#[must_use]
pub fn to_physical(layout: &VectorLayout, centre: [f32; 3], xn: &[f32]) -> Vec<f32> {
    let mut x = layout.denormalise(xn);
    if let Some(b) = layout.block(BlockKind::Translation)
        && b.end - b.start == 3
        && let Some(t) = x.get_mut(b.start..b.end)
    {
        for (v, c) in t.iter_mut().zip(centre) {
            *v += c;
        }
    }
    if let Some(b) = layout.block(BlockKind::Rotation6d)
        && let Some(r) = x.get_mut(b.start..b.end)
        && let Ok(r6) = <[f32; 6]>::try_from(&*r)
    {
        r.copy_from_slice(&to_6d(from_6d(&r6)));
    }
    x
}

/// The inverse of [`to_physical`] (up to the rotation's re-orthonormalisation): a physical
/// grasp in the object frame → the model's normalised `x`, translation relative to `centre`.
#[must_use]
pub fn to_normalised(layout: &VectorLayout, centre: [f32; 3], x: &[f32]) -> Vec<f32> {
    let mut local = x.to_vec();
    if let Some(b) = layout.block(BlockKind::Translation)
        && b.end - b.start == 3
        && let Some(t) = local.get_mut(b.start..b.end)
    {
        for (v, c) in t.iter_mut().zip(centre) {
            *v -= c;
        }
    }
    layout.normalise(&local)
}

/// A sampled flow: every ODE state, and the final grasps in physical units.
#[derive(Debug, Clone)]
pub struct Flow {
    /// `[step 0..=steps][k][dims]`, normalised (the model's `x`; step 0 is the noise).
    pub states: Vec<Vec<Vec<f32>>>,
    /// The final grasps in physical units, object frame (metres, radians), `[k][dims]`:
    /// the last ODE state's, or the last refinement iterate's when refined.
    pub grasps: Vec<Vec<f32>>,
    /// The refinement's iterates after the ODE ([`Flow::with_refinement`]), physical units,
    /// object frame, `[iteration 1..][k][dims]`; empty when not refined.
    pub refined: Vec<Vec<Vec<f32>>>,
    /// The flow time of each state (`i / steps`).
    pub times: Vec<f32>,
    /// The shape's bounding-box centre the translations are relative to (metres, in the
    /// model's frame: see [`Flow::frame`]).
    pub centre: [f32; 3],
    /// The parameters it was drawn with.
    pub params: SampleParams,
    layout: VectorLayout,
    frame: UpFrame,
}

impl Flow {
    /// Builds a flow from flat states (`k × dims` each).
    #[must_use]
    pub fn new(
        flat: &[Vec<f32>],
        dims: usize,
        centre: [f32; 3],
        params: SampleParams,
        layout: VectorLayout,
    ) -> Self {
        let states: Vec<Vec<Vec<f32>>> = flat
            .iter()
            .map(|s| s.chunks_exact(dims.max(1)).map(<[f32]>::to_vec).collect())
            .collect();
        let steps = states.len().saturating_sub(1).max(1);
        #[allow(clippy::cast_precision_loss)]
        let times = (0..states.len()).map(|i| i as f32 / steps as f32).collect();
        let grasps = states
            .last()
            .map(|s| s.iter().map(|x| to_physical(&layout, centre, x)).collect())
            .unwrap_or_default();
        Self {
            states,
            grasps,
            refined: Vec::new(),
            times,
            centre,
            params,
            layout,
            frame: UpFrame::IDENTITY,
        }
    }

    /// The same flow for a shape that was turned into the model's frame by `frame` before
    /// encoding: the grasps (and [`Flow::physical_at`]) are turned back into the object's
    /// frame; the normalised states stay in the model's.
    #[must_use]
    pub fn in_frame(mut self, frame: UpFrame) -> Self {
        self.frame = frame;
        self.grasps = self
            .states
            .last()
            .map(|s| {
                s.iter()
                    .map(|x| frame.state_to_object(&self.layout, self.centre, x))
                    .collect()
            })
            .unwrap_or_default();
        self
    }

    /// The rotation from the model's frame (where the states live) to the object's.
    #[must_use]
    pub fn frame(&self) -> UpFrame {
        self.frame
    }

    /// Number of ODE steps (states − 1).
    #[must_use]
    pub fn steps(&self) -> usize {
        self.states.len().saturating_sub(1)
    }

    /// The flow followed by a refinement of its grasps (`iterates`: physical units, object
    /// frame, `[iteration 1..][k][dims]`); the grasps become the last iterate. No iterates:
    /// the flow unchanged.
    #[must_use]
    pub fn with_refinement(mut self, iterates: Vec<Vec<Vec<f32>>>) -> Self {
        if let Some(last) = iterates.last() {
            self.grasps.clone_from(last);
        }
        self.refined = iterates;
        self
    }

    /// The last index of [`Flow::physical_at`]: the ODE steps, then the refinement's
    /// iterations.
    #[must_use]
    pub fn frames(&self) -> usize {
        self.steps() + self.refined.len()
    }

    /// Whether `frame` (an index of [`Flow::physical_at`]) is a refinement iterate, and
    /// which (1-based), else `None` (an ODE state).
    #[must_use]
    pub fn refine_iteration(&self, frame: usize) -> Option<usize> {
        (frame > self.steps() && frame <= self.frames()).then(|| frame - self.steps())
    }

    /// The grasps the model sampled, before any refinement (the last ODE state), physical
    /// units, object frame.
    #[must_use]
    pub fn sampled(&self) -> Vec<Vec<f32>> {
        self.physical_at(self.steps()).unwrap_or_default()
    }

    /// The layout the states are normalised by.
    #[must_use]
    pub fn layout(&self) -> &VectorLayout {
        &self.layout
    }

    /// The K grasps of frame `step` in physical units, object frame (`None` past
    /// [`Flow::frames`]): ODE state `step` up to [`Flow::steps`], refinement iterate
    /// `step − steps` after it. Intermediate states are not grasps the model vouches for;
    /// this is for looking at the flow.
    #[must_use]
    pub fn physical_at(&self, step: usize) -> Option<Vec<Vec<f32>>> {
        if let Some(it) = self.refine_iteration(step) {
            return self.refined.get(it - 1).cloned();
        }
        self.states.get(step).map(|s| {
            s.iter()
                .map(|x| self.frame.state_to_object(&self.layout, self.centre, x))
                .collect()
        })
    }
}

#[cfg(test)]
#[allow(clippy::unwrap_used, clippy::cast_precision_loss)]
mod tests {
    use super::*;

    /// The error at t = 1 of dx/dt = −x from x(0) = 1 (exact e⁻¹), in f64 terms.
    fn decay_error(solver: Solver, steps: usize) -> f64 {
        let mut f = FnField(|x: &[f32], _t: f32| x.iter().map(|v| -v).collect());
        let s = integrate(&mut f, vec![1.0], steps, solver).unwrap();
        (f64::from(s[steps][0]) - (-1.0f64).exp()).abs()
    }

    /// The error of a rotation field (dx/dt = ω × x in the plane), whose exact flow at
    /// t = 1 is a rotation by ω.
    fn rotation_error(solver: Solver, steps: usize) -> f64 {
        let w = 1.5f32;
        let mut f = FnField(move |x: &[f32], _t: f32| vec![-w * x[1], w * x[0]]);
        let s = integrate(&mut f, vec![1.0, 0.0], steps, solver).unwrap();
        let (c, sn) = (f64::from(w).cos(), f64::from(w).sin());
        let (x, y) = (f64::from(s[steps][0]), f64::from(s[steps][1]));
        ((x - c).powi(2) + (y - sn).powi(2)).sqrt()
    }

    fn time_error(solver: Solver, steps: usize) -> f64 {
        // dx/dt = 3t² has x(1) = 1 from 0: exercises the stage times.
        let mut f = FnField(|_x: &[f32], t: f32| vec![3.0 * t * t]);
        let s = integrate(&mut f, vec![0.0], steps, solver).unwrap();
        (f64::from(s[steps][0]) - 1.0).abs()
    }

    /// The observed order: log2(error(n) / error(2n)).
    fn order(err: impl Fn(usize) -> f64, n: usize) -> f64 {
        (err(n) / err(2 * n)).log2()
    }

    #[test]
    fn integrators_converge_at_their_orders() {
        for (solver, p, n) in [
            (Solver::Euler, 1.0, 16),
            (Solver::Midpoint, 2.0, 8),
            (Solver::Rk4, 4.0, 4),
        ] {
            let d = order(|s| decay_error(solver, s), n);
            let r = order(|s| rotation_error(solver, s), n);
            assert!((d - p).abs() < 0.25, "{solver:?} on −x: order {d:.2}");
            assert!(
                (r - p).abs() < 0.3,
                "{solver:?} on a rotation: order {r:.2}"
            );
        }
        // On dx/dt = 3t² Euler is first order, midpoint second (its error is h²/4) and RK4
        // exact (Simpson's rule integrates cubics).
        assert!((order(|s| time_error(Solver::Euler, s), 16) - 1.0).abs() < 0.1);
        assert!((order(|s| time_error(Solver::Midpoint, s), 16) - 2.0).abs() < 0.1);
        assert!(time_error(Solver::Rk4, 3) < 1e-6);
    }

    #[test]
    fn every_state_is_kept_and_velocity_is_batched() {
        let mut calls = 0;
        let mut f = FnField(|x: &[f32], _t: f32| {
            calls += 1;
            assert_eq!(x.len(), 6); // K = 3 grasps of 2 dims in one call
            vec![1.0; 6]
        });
        let s = integrate(&mut f, vec![0.0; 6], 5, Solver::Midpoint).unwrap();
        assert_eq!(s.len(), 6);
        assert_eq!(calls, 10);
        approx::assert_relative_eq!(s[5][3], 1.0, epsilon = 1e-6);
        approx::assert_relative_eq!(s[2][0], 0.4, epsilon = 1e-6);
        let mut g = FnField(|x: &[f32], _t: f32| x.to_vec());
        assert_eq!(
            integrate(&mut g, vec![2.0], 0, Solver::Rk4).unwrap(),
            vec![vec![2.0]]
        );
    }

    #[test]
    fn noise_is_seeded_standard_normal() {
        let a = noise(20, 31, 7);
        assert_eq!(a, noise(20, 31, 7));
        assert_ne!(a, noise(20, 31, 8));
        // A prefix of K grasps does not depend on K.
        assert_eq!(noise(3, 31, 7)[..], a[..93]);
        let big = noise(1000, 31, 1);
        let n = big.len() as f64;
        let mean = big.iter().map(|&v| f64::from(v)).sum::<f64>() / n;
        let var = big
            .iter()
            .map(|&v| (f64::from(v) - mean).powi(2))
            .sum::<f64>()
            / n;
        assert!(
            mean.abs() < 0.02 && (var - 1.0).abs() < 0.03,
            "{mean} {var}"
        );
    }

    #[test]
    fn physical_vectors_round_trip_through_the_layout() {
        let hand = crate::hand::shadow::ShadowHand::load_default().unwrap();
        let layout = crate::hand::HandModel::layout(&hand).clone();
        let centre = [0.1, -0.2, 0.05];
        let mut x = crate::hand::HandModel::rest_vector(&hand);
        x[0] = 0.12;
        x[1] = -0.15;
        x[2] = 0.2;
        let xn = to_normalised(&layout, centre, &x);
        // The translation is relative to the centre, then scaled by the bounds.
        let b = layout.block(BlockKind::Translation).unwrap();
        let expect0 = 2.0 * (0.12 - 0.1 - layout.lower[b.start])
            / (layout.upper[b.start] - layout.lower[b.start])
            - 1.0;
        approx::assert_relative_eq!(xn[0], expect0, epsilon = 1e-6);
        let back = to_physical(&layout, centre, &xn);
        for (a, b) in back.iter().zip(&x) {
            approx::assert_relative_eq!(a, b, epsilon = 1e-5);
        }
        // A non-orthonormal 6D block comes out orthonormal.
        let r = layout.block(BlockKind::Rotation6d).unwrap();
        let mut skew = xn.clone();
        skew[r.start..r.end].copy_from_slice(&[0.5, 0.1, 0.0, 0.3, 0.9, 0.2]);
        let p = to_physical(&layout, centre, &skew);
        let (a1, a2) = (&p[r.start..r.start + 3], &p[r.start + 3..r.end]);
        let dot: f32 = a1.iter().zip(a2).map(|(a, b)| a * b).sum();
        let n1: f32 = a1.iter().map(|a| a * a).sum();
        approx::assert_relative_eq!(dot, 0.0, epsilon = 1e-5);
        approx::assert_relative_eq!(n1, 1.0, epsilon = 1e-5);
    }

    #[test]
    fn a_flow_denormalises_any_step() {
        let hand = crate::hand::shadow::ShadowHand::load_default().unwrap();
        let layout = crate::hand::HandModel::layout(&hand).clone();
        let dims = layout.dims();
        let params = SampleParams {
            k: 2,
            steps: 3,
            ..SampleParams::default()
        };
        let mut f = FnField(|x: &[f32], _t: f32| x.iter().map(|v| -v).collect());
        let flat = integrate(&mut f, noise(2, dims, 0), 3, Solver::Euler).unwrap();
        let flow = Flow::new(&flat, dims, [0.0, 0.0, 0.3], params, layout.clone());
        assert_eq!(flow.steps(), 3);
        assert_eq!(flow.states[0].len(), 2);
        assert_eq!(flow.states[3][1].len(), dims);
        assert_eq!(flow.times, vec![0.0, 1.0 / 3.0, 2.0 / 3.0, 1.0]);
        assert_eq!(flow.physical_at(3).unwrap(), flow.grasps);
        assert!(flow.physical_at(4).is_none());
        let x0 = flow.physical_at(0).unwrap();
        assert_eq!(
            x0[1],
            to_physical(&layout, [0.0, 0.0, 0.3], &flow.states[0][1])
        );
        let json = serde_json::to_string(&SampleParams::default()).unwrap();
        assert_eq!(json, r#"{"k":20,"steps":10,"solver":"euler","seed":0}"#);
        let p: SampleParams = serde_json::from_str(r#"{"solver":"rk4"}"#).unwrap();
        assert_eq!((p.k, p.steps, p.solver), (20, 10, Solver::Rk4));
        assert_eq!("Midpoint".parse::<Solver>().unwrap(), Solver::Midpoint);
        assert!("heun".parse::<Solver>().is_err());
    }
}
