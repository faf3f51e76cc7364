//! Light motions (SPEC section 2, the `motion` and `aim_at` keys): an orbit, a path through points,
//! and a simulated pendulum.
//!
//! Everything here is a pure function of the light and the time. Frame `k` of an animation must be
//! byte-identical whether it is rendered alone, within a sequence, forwards, backwards or in another
//! process, so the pendulum is integrated on a fixed step grid anchored at `t = 0`: the state at `t`
//! is always "whole steps from 0 to `floor(t / h)`, then one partial step to `t`", whatever was asked
//! before. The checkpoint cache that keeps long times fast stores states of that same grid, so
//! resuming from one replays exactly the same floating-point operations as starting from 0.
//!
//! The work of any query is bounded (issue 15: `--time 1e300` ran forever). An undamped pendulum
//! is periodic with the exact period `4 K(sin(theta0 / 2)) / w`, so its time is first reduced
//! modulo that period (exactly, by `rem_euclid`) and at most one period is integrated: the swing
//! repeats exactly instead of accumulating the integrator's phase error. A damped one is not
//! periodic; it is integrated for at most [`MAX_PENDULUM_STEPS`] grid steps, and a damped pendulum
//! that has come to rest (an exact fixed point of the step) stays there at every later time.
//! Beyond that horizon [`check_time`] reports the time as out of reach; the parser already rejects
//! a damped pendulum that cannot reach the end of its scene's animation.
//!
//! Choices the SPEC leaves open, made here:
//! - Times before 0: a looped path and an orbit wrap (they are periodic); a path without loop holds
//!   its first point; a pendulum has not been released yet and hangs at its release angle.
//! - Catmull-Rom at the ends of a path without loop: the missing outer knots are the end knots
//!   reflected through their neighbours (`P[-1] = 2 P[0] - P[1]`), so a two-point path is the same
//!   straight, constant-speed segment under either interpolation.
//! - Pendulum in a tilted plane: only the component of gravity that lies in the swing plane drives
//!   it (a hinge whose axis is `plane_normal`), so `g_eff = gravity * |(-y) projected into the
//!   plane|`. For the usual vertical plane this is exactly `gravity`. A horizontal plane
//!   (`plane_normal` parallel to y) is the limit `g_eff = 0`: the light stays where it was released,
//!   measured from world +x projected into the plane.
//! - Pendulum angle: `position = pivot + length * (cos(theta) * rest + sin(theta) * (plane_normal x
//!   rest))`, with `rest` the downward direction in the plane; a positive amplitude starts on the
//!   `plane_normal x rest` side (for `plane_normal = +z`: towards +x).

use crate::scene::types::{Interpolation, Light, LightKind, Motion, PosedLight};
use glam::DVec3;
use std::collections::HashMap;
use std::f64::consts::TAU;
use std::sync::{Mutex, OnceLock};
use std::time::Instant;

/// The light at time `t` (seconds): its motion applied to the position; a spot aimed at `aim_at`
/// when that is set, along the rod (away from the pivot) when it hangs on a pendulum, else along
/// its written direction. Directional lights never move.
pub fn pose(light: &Light, t: f64) -> PosedLight {
    let (position, direction) = match light.kind {
        // The parser rejects a directional light with a motion; ignoring one keeps this total.
        LightKind::Directional => (light.position, light.direction),
        LightKind::Point | LightKind::Spot => {
            let (position, rod) = match &light.motion {
                None => (light.position, None),
                Some(motion) => match Pendulum::from_motion(motion) {
                    Some(p) => {
                        let theta = p.state(t).theta;
                        (p.position_at_angle(theta), Some(p.rod_direction(theta)))
                    }
                    None => (position(motion, t), None),
                },
            };
            let mut direction = light.direction;
            if light.kind == LightKind::Spot {
                if let Some(rod) = rod {
                    direction = rod;
                }
                // A zero-length aim (the light sits on its target) keeps the direction it would
                // have had without aim_at rather than producing NaN.
                if let Some(aimed) = light.aim_at.and_then(|a| (a - position).try_normalize()) {
                    direction = aimed;
                }
            }
            (position, direction)
        }
    };
    PosedLight {
        kind: light.kind,
        position,
        direction,
        ambient: light.ambient,
        diffuse: light.diffuse,
        specular: light.specular,
        attenuation: light.attenuation,
        cutoff: light.cutoff,
        exponent: light.exponent,
    }
}

/// Where a motion puts the light at time `t` (seconds).
pub fn position(motion: &Motion, t: f64) -> DVec3 {
    match motion {
        Motion::Orbit {
            center,
            axis,
            radius,
            period,
            phase,
        } => orbit_position(*center, *axis, *radius, *period, *phase, t),
        Motion::Path {
            points,
            period,
            interpolation,
            looped,
        } => path_position(points, *period, *interpolation, *looped, t),
        Motion::Pendulum { pivot, .. } => {
            Pendulum::from_motion(motion).map_or(*pivot, |p| p.position(t))
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Orbit

/// The orbit's in-plane reference direction `e`: world +x projected into the plane perpendicular
/// to `axis`, or world +z where the axis is (numerically) parallel to x. The threshold only has to
/// keep the normalisation well conditioned: below it the projection is mostly rounding error.
fn orbit_reference(axis: DVec3) -> DVec3 {
    let px = DVec3::X - axis * axis.x;
    let len = px.length();
    if len > 1e-9 {
        px / len
    } else {
        // Projected too, so that e stays exactly perpendicular to an axis that is only nearly x.
        (DVec3::Z - axis * axis.z)
            .try_normalize()
            .unwrap_or(DVec3::Z)
    }
}

/// `t / period` reduced to one turn, `[0, 1]`, for any finite `t` and positive `period`: the
/// exact remainder first, so that a huge `t` (or a tiny period) cannot overflow the quotient.
fn turns(t: f64, period: f64) -> f64 {
    if period.is_finite() && period > 0.0 && t.is_finite() {
        t.rem_euclid(period) / period
    } else {
        0.0
    }
}

fn orbit_position(
    center: DVec3,
    axis: DVec3,
    radius: f64,
    period: f64,
    phase: f64,
    t: f64,
) -> DVec3 {
    let axis = axis.try_normalize().unwrap_or(DVec3::Y);
    let e = orbit_reference(axis);
    // Reducing t / period to one turn before scaling by 2 pi keeps the angle accurate at large t
    // (phi itself would lose digits as it grows); it is the SPEC's phi modulo 360 degrees.
    let phi = phase.to_radians() + TAU * turns(t, period);
    let (s, c) = phi.sin_cos();
    center + radius * (c * e + s * axis.cross(e))
}

// ---------------------------------------------------------------------------------------------
// Path

/// `a` at `s = 0` and `b` at `s = 1`, both exactly (`a + (b - a) * s` can miss `b` by an ulp).
fn lerp(a: DVec3, b: DVec3, s: f64) -> DVec3 {
    a * (1.0 - s) + b * s
}

/// Uniform Catmull-Rom between `p1` (s = 0) and `p2` (s = 1). The basis-weight form makes the
/// weights exactly (0, 1, 0, 0) and (0, 0, 1, 0) at the ends, so the knots are hit bit-exactly.
fn catmull_rom(p0: DVec3, p1: DVec3, p2: DVec3, p3: DVec3, s: f64) -> DVec3 {
    let s2 = s * s;
    let s3 = s2 * s;
    let w0 = 0.5 * (-s + 2.0 * s2 - s3);
    let w1 = 0.5 * (2.0 - 5.0 * s2 + 3.0 * s3);
    let w2 = 0.5 * (s + 4.0 * s2 - 3.0 * s3);
    let w3 = 0.5 * (s3 - s2);
    p0 * w0 + p1 * w1 + p2 * w2 + p3 * w3
}

/// Splits a position `u` measured in segments into (segment, fraction). A `u` within rounding of a
/// whole number is snapped to it, so that a time computed as `j * period / k` lands exactly on knot
/// `j` instead of at fraction 0.9999999999999999 of the segment before.
fn segment_of(u: f64) -> (usize, f64) {
    let r = u.round();
    let u = if (u - r).abs() <= 1e-12 * r.abs().max(1.0) {
        r
    } else {
        u
    };
    let i = u.floor();
    (i as usize, u - i)
}

fn path_position(
    points: &[DVec3],
    period: f64,
    interpolation: Interpolation,
    looped: bool,
    t: f64,
) -> DVec3 {
    let k = points.len();
    let Some(&first) = points.first() else {
        return DVec3::ZERO;
    };
    if k == 1 || !(period > 0.0 && period.is_finite()) || !t.is_finite() {
        return first;
    }
    let (i, s) = if looped {
        let (i, s) = segment_of(turns(t, period) * k as f64);
        // rem_euclid may round a tiny negative t up to a whole turn: that is knot 0 again.
        if i >= k {
            (0, 0.0)
        } else {
            (i, s)
        }
    } else {
        if t <= 0.0 {
            return first;
        }
        if t >= period {
            return points[k - 1];
        }
        let (i, s) = segment_of(t / period * (k - 1) as f64);
        if i >= k - 1 {
            return points[k - 1];
        }
        (i, s)
    };
    let knot = |j: isize| -> DVec3 {
        if looped {
            points[j.rem_euclid(k as isize) as usize]
        } else if j < 0 {
            2.0 * points[0] - points[1]
        } else if j as usize >= k {
            2.0 * points[k - 1] - points[k - 2]
        } else {
            points[j as usize]
        }
    };
    let i = i as isize;
    match interpolation {
        Interpolation::Linear => lerp(knot(i), knot(i + 1), s),
        Interpolation::CatmullRom => catmull_rom(knot(i - 1), knot(i), knot(i + 1), knot(i + 2), s),
    }
}

// ---------------------------------------------------------------------------------------------
// Pendulum

/// A symmetric composition of the damped Strang step (see [`Pendulum`]). All are symplectic when
/// undamped and time-reversible, so energy errors stay bounded instead of drifting.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Scheme {
    /// Kick-drift-kick, second order, one force evaluation per step.
    Leapfrog,
    /// Yoshida's triple jump, fourth order, three force evaluations per step.
    Yoshida4,
    /// Suzuki's five-stage fractal, fourth order, five evaluations per step, with a far smaller
    /// error constant than the triple jump (its backward stage is much shorter).
    Suzuki4,
}

/// 1 / (2 - 2^(1/3)). The middle weights below are derived from the outer ones so that the weights
/// sum to 1 as exactly as floating point allows.
const YOSHIDA_OUTER: f64 = 1.351_207_191_959_657_5;
const YOSHIDA: [f64; 3] = [YOSHIDA_OUTER, 1.0 - 2.0 * YOSHIDA_OUTER, YOSHIDA_OUTER];
/// 1 / (4 - 4^(1/3)).
const SUZUKI_OUTER: f64 = 0.414_490_771_794_375_7;
const SUZUKI: [f64; 5] = [
    SUZUKI_OUTER,
    SUZUKI_OUTER,
    1.0 - 4.0 * SUZUKI_OUTER,
    SUZUKI_OUTER,
    SUZUKI_OUTER,
];
const MAX_STAGES: usize = 5;

impl Scheme {
    fn weights(self) -> &'static [f64] {
        match self {
            Scheme::Leapfrog => &[1.0],
            Scheme::Yoshida4 => &YOSHIDA,
            Scheme::Suzuki4 => &SUZUKI,
        }
    }

    /// Force evaluations per step (the one at the start is shared with the previous step's end).
    pub fn stages(self) -> usize {
        self.weights().len()
    }
}

/// Steps per small-angle period `T0 = 2 pi sqrt(L / g_eff)`. Measured (INTEGRATOR.md): with
/// [`Scheme::Suzuki4`] the position error over ten periods is 4e-7 rod lengths at 30 degrees,
/// 1.2e-6 at 170 and 4e-6 at 179, costing about 8 microseconds per small-angle period; the error
/// grows linearly with time, so even after 5000 periods it stays below 1e-3 rod lengths (invisible),
/// while each halving of the step doubles the cost of long animations. The step follows the
/// stiffness, so a pendulum whose period is far below the frame interval is as accurate as any.
pub const STEPS_PER_PERIOD: f64 = 100.0;

/// Above this `damping * h` the fourth-order composition's backward stage amplifies by
/// `exp(damping * 0.66 * h)` and loses to the damped leapfrog, whose stages all go forwards and
/// which stays stable for any damping (its kicks are exact exponentials). Measured at 60 degrees
/// (INTEGRATOR.md): Suzuki is 200 times more accurate at `damping * h = 1`, 7 times at 5, loses at
/// 20 and diverges at 100. At such damping the motion is a slow creep for which second order is
/// ample. Damping thus picks the scheme, not the step: shrinking h to 1 / damping would make a
/// heavily damped pendulum cost millions of steps per second for a light that barely moves.
const MAX_DAMPING_STEP: f64 = 1.0;

/// Grid states between cached checkpoints: bounds the work of any query to this many steps beyond
/// the nearest checkpoint, at 16 bytes per checkpoint.
const CHECKPOINT_STEPS: u64 = 1024;
/// A table never grows beyond this many checkpoints (64 MiB); later states are recomputed.
const MAX_CHECKPOINTS: usize = 1 << 22;
/// Distinct pendulums kept in the cache; past this the cache starts over (results do not change).
const MAX_CACHED_PENDULUMS: usize = 64;
/// The most grid steps a damped pendulum is integrated for (2^22: 0.2 to 0.8 s of one core at the
/// 50 to 200 ns per Suzuki step measured on the 2-core CI machine). Past it [`Pendulum::try_state`] refuses the time, unless the
/// pendulum has come to rest by then.
pub const MAX_PENDULUM_STEPS: u64 = 1 << 22;
/// The shortest small-angle period the parser accepts: below it the swing is finer than any frame
/// rate lampa allows (at most 1000 fps) can show, and `g / L` heads for overflow.
pub const MIN_PENDULUM_PERIOD: f64 = 1e-6;

/// The angle from the rest direction (radians) and its rate (radians per second).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PendulumState {
    /// Radians from the rest direction, positive toward the swing's side vector.
    pub theta: f64,
    /// Angular velocity, radians per second.
    pub omega: f64,
}

/// The fixed coefficients of one step of duration `tau`: kick `i` maps `omega` to
/// `omega * decay[i] - w2 * sin(theta) * impulse[i]` (the exact flow of
/// `omega' = -w2 sin(theta) - c omega` with theta frozen), drift `i` adds `drift[i] * omega` to theta.
#[derive(Clone, Copy, Debug)]
struct StepPlan {
    stages: usize,
    decay: [f64; MAX_STAGES + 1],
    impulse: [f64; MAX_STAGES + 1],
    drift: [f64; MAX_STAGES],
}

impl StepPlan {
    fn new(scheme: Scheme, damping: f64, tau: f64) -> StepPlan {
        let w = scheme.weights();
        let mut plan = StepPlan {
            stages: w.len(),
            decay: [1.0; MAX_STAGES + 1],
            impulse: [0.0; MAX_STAGES + 1],
            drift: [0.0; MAX_STAGES],
        };
        // Adjacent half-kicks of consecutive stages are fused: the kick flows with theta frozen
        // compose exactly, and it saves a force evaluation per stage.
        for i in 0..=w.len() {
            let before = if i > 0 { w[i - 1] } else { 0.0 };
            let after = if i < w.len() { w[i] } else { 0.0 };
            let dt = 0.5 * (before + after) * tau;
            plan.decay[i] = (-damping * dt).exp();
            // (1 - exp(-c dt)) / c, tending to dt as c -> 0 without cancellation.
            plan.impulse[i] = if damping > 0.0 {
                -(-damping * dt).exp_m1() / damping
            } else {
                dt
            };
        }
        for (i, wi) in w.iter().enumerate() {
            plan.drift[i] = wi * tau;
        }
        plan
    }
}

/// A pendulum light: `theta'' = -(g_eff / L) sin(theta) - damping * theta'`, released at rest at
/// the amplitude, integrated on a fixed grid of step [`Pendulum::step`] from `t = 0`.
///
/// The integrator splits the flow into a drift (`theta' = omega`, exact) and a kick with theta
/// frozen (`omega' = -w2 sin(theta) - c omega`, linear in omega, solved exactly with exponentials),
/// composed symmetrically (Strang), then lifted to fourth order by a symmetric composition
/// ([`Scheme`]). Undamped, every stage is symplectic, so energy oscillates within O(h^4) and never
/// drifts, even near 180 degrees; damped, the exact exponential keeps the decay right, and the
/// plain damped Strang step (which [`Pendulum::new`] switches to at large `damping * h`) is stable
/// for any damping.
#[derive(Clone, Debug)]
pub struct Pendulum {
    pivot: DVec3,
    length: f64,
    /// Downward direction within the swing plane (theta = 0).
    rest: DVec3,
    /// `plane_normal x rest` (theta = +90 degrees).
    side: DVec3,
    theta0: f64,
    /// `g_eff / L`, the squared small-angle angular frequency.
    w2: f64,
    damping: f64,
    h: f64,
    scheme: Scheme,
    full: StepPlan,
    /// No force or no displacement: the light stays where it was released.
    at_rest: bool,
    /// The exact period when undamped (a finite, positive number), else infinity: undamped times
    /// are reduced modulo it.
    period: f64,
}

impl Pendulum {
    /// The pendulum of a `Motion::Pendulum`; `None` for other motions.
    pub fn from_motion(motion: &Motion) -> Option<Pendulum> {
        match *motion {
            Motion::Pendulum {
                pivot,
                length,
                amplitude,
                plane_normal,
                damping,
                gravity,
            } => Some(Pendulum::new(
                pivot,
                length,
                amplitude,
                plane_normal,
                damping,
                gravity,
            )),
            _ => None,
        }
    }

    /// A pendulum with lampa's step: [`STEPS_PER_PERIOD`] steps per small-angle period.
    pub fn new(
        pivot: DVec3,
        length: f64,
        amplitude_deg: f64,
        plane_normal: DVec3,
        damping: f64,
        gravity: f64,
    ) -> Pendulum {
        let mut p = Pendulum::with_step(
            pivot,
            length,
            amplitude_deg,
            plane_normal,
            damping,
            gravity,
            1.0,
            Scheme::Suzuki4,
        );
        let h = p.small_angle_period() / STEPS_PER_PERIOD;
        let scheme = if p.damping * h > MAX_DAMPING_STEP {
            Scheme::Leapfrog
        } else {
            Scheme::Suzuki4
        };
        p.set_step(h, scheme);
        p
    }

    /// A pendulum with a chosen step and scheme (for studies and tests); `h` must be positive. Unlike
    /// [`Pendulum::new`], it does not guard the fourth-order schemes against `damping * h` above
    /// about 20, where they diverge.
    #[allow(clippy::too_many_arguments)]
    pub fn with_step(
        pivot: DVec3,
        length: f64,
        amplitude_deg: f64,
        plane_normal: DVec3,
        damping: f64,
        gravity: f64,
        h: f64,
        scheme: Scheme,
    ) -> Pendulum {
        let normal = plane_normal.try_normalize().unwrap_or(DVec3::Z);
        let down = DVec3::NEG_Y - normal * (-normal.y);
        let down_len = down.length();
        let (rest, g_scale) = if down_len > 1e-9 {
            (down / down_len, down_len)
        } else {
            (orbit_reference(normal), 0.0)
        };
        let side = normal.cross(rest);
        let length = if length.is_finite() { length } else { 0.0 };
        let theta0 = if amplitude_deg.is_finite() {
            amplitude_deg.to_radians()
        } else {
            0.0
        };
        let w2 = if length > 0.0 && gravity.is_finite() {
            gravity * g_scale / length
        } else {
            0.0
        };
        // Negative damping would grow without bound into infinities; the parser rejects it.
        let damping = if damping.is_finite() {
            damping.max(0.0)
        } else if damping > 0.0 {
            f64::MAX
        } else {
            0.0
        };
        let at_rest = theta0 == 0.0 || w2 == 0.0 || !w2.is_finite();
        let period = if damping == 0.0 && !at_rest {
            exact_period(w2, theta0.abs())
        } else {
            f64::INFINITY
        };
        let mut p = Pendulum {
            pivot,
            length,
            rest,
            side,
            theta0,
            w2: if w2.is_finite() { w2 } else { 0.0 },
            damping,
            h: 1.0,
            scheme,
            full: StepPlan::new(scheme, damping, 1.0),
            at_rest,
            period: if period.is_finite() && period > 0.0 {
                period
            } else {
                f64::INFINITY
            },
        };
        p.set_step(h, scheme);
        p
    }

    fn set_step(&mut self, h: f64, scheme: Scheme) {
        self.h = if h > 0.0 && h.is_finite() { h } else { 1.0 };
        self.scheme = scheme;
        self.full = StepPlan::new(scheme, self.damping, self.h);
    }

    /// `2 pi sqrt(L / g_eff)`; infinite when nothing pulls it.
    pub fn small_angle_period(&self) -> f64 {
        if self.w2 == 0.0 {
            f64::INFINITY
        } else {
            TAU / self.w2.abs().sqrt()
        }
    }

    /// The integration step in seconds.
    pub fn step(&self) -> f64 {
        self.h
    }

    /// The integration scheme this pendulum steps with.
    pub fn scheme(&self) -> Scheme {
        self.scheme
    }

    /// The squared small-angle angular frequency `g_eff / L`.
    pub fn w2(&self) -> f64 {
        self.w2
    }

    /// The release state (t = 0).
    pub fn initial(&self) -> PendulumState {
        PendulumState {
            theta: self.theta0,
            omega: 0.0,
        }
    }

    /// Energy per unit `m L^2`: `omega^2 / 2 + w2 (1 - cos theta)`.
    pub fn energy(&self, s: PendulumState) -> f64 {
        0.5 * s.omega * s.omega + self.w2 * (1.0 - s.theta.cos())
    }

    /// The light's position when the rod is at `theta` radians from rest.
    pub fn position_at_angle(&self, theta: f64) -> DVec3 {
        self.pivot + self.length * self.rod_direction(theta)
    }

    /// Unit vector from the pivot along the rod, away from it.
    pub fn rod_direction(&self, theta: f64) -> DVec3 {
        let (s, c) = theta.sin_cos();
        c * self.rest + s * self.side
    }

    /// The light's position at `t` seconds after release (integrated, from the cache where it can
    /// be).
    pub fn position(&self, t: f64) -> DVec3 {
        self.position_at_angle(self.state(t).theta)
    }

    /// The state at time `t`, using (and filling) the process-wide checkpoint cache.
    pub fn state(&self, t: f64) -> PendulumState {
        self.state_impl(t, true)
    }

    /// The state at time `t`, integrated from 0 without the cache: bit-identical to [`Self::state`].
    pub fn state_uncached(&self, t: f64) -> PendulumState {
        self.state_impl(t, false)
    }

    /// The state at time `t`, or `Err(horizon)` when `t` lies beyond the last time this pendulum
    /// can be simulated to (a damped pendulum still swinging after [`MAX_PENDULUM_STEPS`] steps).
    pub fn try_state(&self, t: f64) -> Result<PendulumState, f64> {
        match self.grid_time(t) {
            GridTime::Initial => Ok(self.initial()),
            GridTime::Grid { n, tau } if n <= MAX_PENDULUM_STEPS => {
                Ok(self.finish(self.grid_state_cached(n), tau))
            }
            GridTime::Grid { .. } => {
                let last = self.grid_state_cached(MAX_PENDULUM_STEPS);
                if last == REST {
                    Ok(REST)
                } else {
                    Err(self.horizon_of(last))
                }
            }
        }
    }

    /// The latest time [`Self::try_state`] accepts: infinite for an undamped pendulum (its time is
    /// reduced modulo the period) and for one that comes to rest within the step cap.
    pub fn horizon(&self) -> f64 {
        if self.at_rest || self.period.is_finite() {
            return f64::INFINITY;
        }
        self.horizon_of(self.grid_state_cached(MAX_PENDULUM_STEPS))
    }

    fn horizon_of(&self, last: PendulumState) -> f64 {
        if last == REST {
            f64::INFINITY
        } else {
            MAX_PENDULUM_STEPS as f64 * self.h
        }
    }

    /// Where `t` falls on the step grid, after the reductions that bound the work.
    fn grid_time(&self, t: f64) -> GridTime {
        // Before release (and for a meaningless time) it hangs at the release angle.
        if self.at_rest || t <= 0.0 || !t.is_finite() {
            return GridTime::Initial;
        }
        // Exact: rem_euclid of floats is computed without rounding.
        let t = if self.period.is_finite() {
            t.rem_euclid(self.period)
        } else {
            t
        };
        if t <= 0.0 {
            return GridTime::Initial;
        }
        let n = (t / self.h).floor();
        let tau = t - n * self.h;
        // Saturates for huge t; such a time is past the step cap, which refuses it.
        GridTime::Grid { n: n as u64, tau }
    }

    fn finish(&self, grid: PendulumState, tau: f64) -> PendulumState {
        if tau == 0.0 {
            grid
        } else {
            self.partial_step(grid, tau)
        }
    }

    fn state_impl(&self, t: f64, cached: bool) -> PendulumState {
        match self.grid_time(t) {
            GridTime::Initial => self.initial(),
            GridTime::Grid { n, tau } => {
                // Past the cap the state is the last one simulated (or rest): total and bounded.
                // Callers that must not show it check the time with [`check_time`] first.
                let capped = n.min(MAX_PENDULUM_STEPS);
                let tau = if capped < n { 0.0 } else { tau };
                let grid = if cached {
                    self.grid_state_cached(capped)
                } else {
                    self.advance(self.initial(), capped)
                };
                self.finish(grid, tau)
            }
        }
    }

    /// `n` whole steps of the grid from `s`.
    pub fn advance(&self, s: PendulumState, n: u64) -> PendulumState {
        let plan = &self.full;
        let (mut theta, mut omega) = (s.theta, s.omega);
        let mut force = self.w2 * theta.sin();
        for _ in 0..n {
            for i in 0..plan.stages {
                omega = omega * plan.decay[i] - force * plan.impulse[i];
                theta += plan.drift[i] * omega;
                force = self.w2 * theta.sin();
            }
            omega = omega * plan.decay[plan.stages] - force * plan.impulse[plan.stages];
            // A damped swing would otherwise decay into subnormal floats, which are two orders of
            // magnitude slower and can settle into a limit cycle of a few ulps instead of zero.
            // An angle of 1e-200 radians is rest; (0, 0) is an exact fixed point of the step.
            if theta.abs() < 1e-200 && omega.abs() < 1e-200 {
                return REST;
            }
        }
        PendulumState { theta, omega }
    }

    /// One step of the same scheme but of length `tau`, from a grid state to the time asked.
    fn partial_step(&self, s: PendulumState, tau: f64) -> PendulumState {
        let plan = StepPlan::new(self.scheme, self.damping, tau);
        let (mut theta, mut omega) = (s.theta, s.omega);
        for i in 0..plan.stages {
            omega = omega * plan.decay[i] - self.w2 * theta.sin() * plan.impulse[i];
            theta += plan.drift[i] * omega;
        }
        omega = omega * plan.decay[plan.stages] - self.w2 * theta.sin() * plan.impulse[plan.stages];
        PendulumState { theta, omega }
    }

    fn cache_key(&self) -> CacheKey {
        (
            self.w2.to_bits(),
            self.theta0.to_bits(),
            self.damping.to_bits(),
            self.h.to_bits(),
            self.scheme,
        )
    }

    /// The grid state after `n` steps, resumed from the nearest cached checkpoint at or before it.
    /// Checkpoint `j` is `advance(initial, j * CHECKPOINT_STEPS)` computed one block at a time,
    /// which performs exactly the operations of the uncached path, so the floats are the same.
    fn grid_state_cached(&self, n: u64) -> PendulumState {
        let key = self.cache_key();
        let block = n / CHECKPOINT_STEPS;
        let (start, mut s) = {
            let mut cache = lock_cache();
            if !cache.contains_key(&key) && cache.len() >= MAX_CACHED_PENDULUMS {
                cache.clear();
            }
            let table = cache.entry(key).or_insert_with(|| vec![self.initial()]);
            let j = (table.len() - 1).min(block as usize);
            (j as u64, table[j])
        };
        // Integrate outside the lock so that other lights (and threads) are not held up.
        let mut fresh = Vec::new();
        for j in start..block {
            if s == REST {
                // (0, 0) is a fixed point of every step: nothing later can differ.
                break;
            }
            s = self.advance(s, CHECKPOINT_STEPS);
            if (j as usize + 2) <= MAX_CHECKPOINTS {
                fresh.push(s);
            }
        }
        if !fresh.is_empty() {
            let mut cache = lock_cache();
            if let Some(table) = cache.get_mut(&key) {
                // Another thread may have extended the table meanwhile, with identical values.
                if table.len() == start as usize + 1 {
                    table.extend(fresh);
                }
            }
        }
        if s == REST {
            return REST;
        }
        self.advance(s, n - block * CHECKPOINT_STEPS)
    }
}

/// The bottom of the swing, at rest: an exact fixed point of the step.
const REST: PendulumState = PendulumState {
    theta: 0.0,
    omega: 0.0,
};

enum GridTime {
    /// The release state: before release, or a time that reduces to 0.
    Initial,
    /// `n` whole steps, then a partial step of `tau` seconds.
    Grid { n: u64, tau: f64 },
}

/// Whether every motion in `lights` can be posed at time `t`: `Err` names the first light (by its
/// index in `lights`) whose damped pendulum cannot be simulated that far, and how far it can be.
pub fn check_time(lights: &[Light], t: f64) -> Result<(), TimeOutOfReach> {
    for (index, light) in lights.iter().enumerate() {
        if light.kind == LightKind::Directional {
            continue;
        }
        let Some(p) = light.motion.as_ref().and_then(Pendulum::from_motion) else {
            continue;
        };
        if let Err(horizon) = p.try_state(t) {
            return Err(TimeOutOfReach {
                light: index,
                time: t,
                horizon,
                step: p.step(),
            });
        }
    }
    Ok(())
}

/// A time beyond what a damped pendulum light can be simulated to (see [`check_time`]).
#[derive(Clone, Debug, PartialEq)]
pub struct TimeOutOfReach {
    /// Index of the light in the scene's light list.
    pub light: usize,
    /// The time asked for, in seconds.
    pub time: f64,
    /// The latest time it can be posed at.
    pub horizon: f64,
    /// Its integration step in seconds.
    pub step: f64,
}

impl std::fmt::Display for TimeOutOfReach {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "time {} s is beyond what light[{}].motion can be simulated to: a damped pendulum is \
             integrated step by step ({:.3e} s a step, at most {MAX_PENDULUM_STEPS} steps), which \
             reaches {} s while it is still swinging; ask for a time up to that, or give it more \
             damping or a longer period",
            seconds(self.time),
            self.light,
            self.step,
            seconds(self.horizon)
        )
    }
}

/// A time for messages: plain when it reads well, else in exponent form (1e300, not 301 digits).
fn seconds(t: f64) -> String {
    if t == 0.0 || (1e-3..1e7).contains(&t.abs()) {
        format!("{}", (t * 1e6).round() / 1e6)
    } else {
        format!("{t:e}")
    }
}

impl std::error::Error for TimeOutOfReach {}

type CacheKey = (u64, u64, u64, u64, Scheme);
type Cache = HashMap<CacheKey, Vec<PendulumState>>;

fn lock_cache() -> std::sync::MutexGuard<'static, Cache> {
    static CACHE: OnceLock<Mutex<Cache>> = OnceLock::new();
    // A panic elsewhere cannot leave a half-written table (tables only grow by whole, correct
    // checkpoints), so a poisoned lock is still safe to use.
    CACHE
        .get_or_init(|| Mutex::new(HashMap::new()))
        .lock()
        .unwrap_or_else(|e| e.into_inner())
}

// ---------------------------------------------------------------------------------------------
// Integrator study: error against run time

/// One row of [`integrator_study`].
#[derive(Clone, Debug)]
pub struct StudyRow {
    /// Which pendulum setup the row measures.
    pub case: String,
    /// The integration scheme measured.
    pub scheme: Scheme,
    /// Steps per small-angle period T0.
    pub steps_per_t0: f64,
    /// Largest distance from the reference over ten periods, in rod lengths.
    pub max_error: f64,
    /// Measured cost of whole grid steps, nanoseconds per simulated second (for T0 = 2 s); NaN
    /// where not timed.
    pub ns_per_sim_second: f64,
}

/// The complete elliptic integral of the first kind `K(k)`, by the arithmetic-geometric mean.
pub fn elliptic_k(k: f64) -> f64 {
    let (mut a, mut b) = (1.0, (1.0 - k * k).max(0.0).sqrt());
    for _ in 0..64 {
        if (a - b).abs() <= 1e-16 * a {
            break;
        }
        let (an, bn) = (0.5 * (a + b), (a * b).sqrt());
        a = an;
        b = bn;
    }
    std::f64::consts::FRAC_PI_2 / a
}

/// The exact period of an undamped pendulum released at rest at `theta0` (radians).
pub fn exact_period(w2: f64, theta0: f64) -> f64 {
    4.0 / w2.sqrt() * elliptic_k((0.5 * theta0).sin())
}

/// Grid states at the sample times `times` (increasing), marching along the grid once.
fn sample_positions(p: &Pendulum, times: &[f64]) -> Vec<DVec3> {
    let mut grid = p.initial();
    let mut at = 0u64;
    times
        .iter()
        .map(|&t| {
            let n = (t / p.h).floor();
            let tau = t - n * p.h;
            let n = n as u64;
            grid = p.advance(grid, n - at);
            at = n;
            p.position_at_angle(p.partial_step(grid, tau).theta)
        })
        .collect()
}

/// Error against run time for the pendulum integrators: for each case (30 degrees, 170 degrees,
/// 179 degrees, 30 degrees damped) and scheme, and steps per small-angle period from 10 to 2000,
/// the largest position error over ten periods against a Suzuki run at T0 / 20000, and the measured
/// cost; then, at lampa's step, a damping sweep (60 degrees, no timing) that places the switch from
/// Suzuki to the damped leapfrog.
pub fn integrator_study() -> Vec<StudyRow> {
    // L = g / pi^2 gives T0 = 2 s exactly, so "per simulated second" is "per half period".
    let g = 9.81;
    let length = g / (std::f64::consts::PI * std::f64::consts::PI);
    let cases: [(&str, f64, f64); 4] = [
        ("30 deg", 30.0, 0.0),
        ("170 deg", 170.0, 0.0),
        ("179 deg", 179.0, 0.0),
        ("30 deg, damping 0.5/s", 30.0, 0.5),
    ];
    let make = |amp: f64, c: f64, h: f64, scheme: Scheme| {
        Pendulum::with_step(DVec3::ZERO, length, amp, DVec3::Z, c, g, h, scheme)
    };
    let t0 = 2.0;
    let mut rows = Vec::new();
    for (name, amp, c) in cases {
        let probe = make(amp, c, 1.0, Scheme::Suzuki4);
        let period = if c == 0.0 {
            exact_period(probe.w2, probe.theta0)
        } else {
            t0
        };
        let span = 10.0 * period;
        let times: Vec<f64> = (1..=2000).map(|i| span * i as f64 / 2000.0).collect();
        let reference = sample_positions(&make(amp, c, t0 / 20000.0, Scheme::Suzuki4), &times);
        for scheme in [Scheme::Leapfrog, Scheme::Yoshida4, Scheme::Suzuki4] {
            for n in [10.0, 20.0, 50.0, 100.0, 200.0, 500.0, 1000.0, 2000.0] {
                let p = make(amp, c, t0 / n, scheme);
                let got = sample_positions(&p, &times);
                let max_error = got
                    .iter()
                    .zip(&reference)
                    .map(|(a, b)| (*a - *b).length() / length)
                    .fold(0.0, f64::max);
                // The same ten periods, repeated until well above the clock's resolution; the
                // fastest of several rounds, since other processes only ever add time.
                let steps = (span / p.h).ceil() as u64;
                let mut best = f64::INFINITY;
                for _ in 0..7 {
                    let start = Instant::now();
                    let mut runs = 0u64;
                    while runs == 0 || start.elapsed().as_secs_f64() < 0.002 {
                        std::hint::black_box(p.advance(p.initial(), std::hint::black_box(steps)));
                        runs += 1;
                    }
                    let sim_seconds = (runs * steps) as f64 * p.h;
                    best = best.min(start.elapsed().as_secs_f64() * 1e9 / sim_seconds);
                }
                rows.push(StudyRow {
                    case: name.to_string(),
                    scheme,
                    steps_per_t0: n,
                    max_error,
                    ns_per_sim_second: best,
                });
            }
        }
    }
    // Damping sweep at lampa's step: where the fourth-order composition stops paying. The reference
    // is the damped leapfrog at h / 200, the one scheme stable at every damping.
    let h = t0 / STEPS_PER_PERIOD;
    let times: Vec<f64> = (1..=1000).map(|i| 10.0 * t0 * i as f64 / 1000.0).collect();
    for ch in [0.1, 1.0, 5.0, 20.0, 100.0] {
        let c = ch / h;
        let reference = sample_positions(&make(60.0, c, h / 200.0, Scheme::Leapfrog), &times);
        for scheme in [Scheme::Leapfrog, Scheme::Suzuki4] {
            let got = sample_positions(&make(60.0, c, h, scheme), &times);
            let max_error = got
                .iter()
                .zip(&reference)
                .map(|(a, b)| (*a - *b).length() / length)
                .fold(0.0, f64::max);
            rows.push(StudyRow {
                case: format!("60 deg, damping * h = {ch}"),
                scheme,
                steps_per_t0: STEPS_PER_PERIOD,
                max_error,
                ns_per_sim_second: f64::NAN,
            });
        }
    }
    rows
}

/// [`integrator_study`] as a markdown table.
pub fn integrator_study_markdown(rows: &[StudyRow]) -> String {
    let mut out = String::from(
        "| case | scheme | steps per T0 | max error / L (10 periods) | ns per simulated s |\n\
         |---|---|---:|---:|---:|\n",
    );
    for r in rows {
        out.push_str(&format!(
            "| {} | {:?} | {} | {:.2e} | {} |\n",
            r.case,
            r.scheme,
            r.steps_per_t0,
            r.max_error,
            if r.ns_per_sim_second.is_finite() {
                format!("{:.0}", r.ns_per_sim_second)
            } else {
                "-".to_string()
            }
        ));
    }
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    const G: f64 = 9.81;

    fn assert_close(a: DVec3, b: DVec3, tol: f64, what: &str) {
        assert!((a - b).length() <= tol, "{what}: {a} vs {b}");
    }

    fn pendulum(length: f64, amplitude: f64, damping: f64) -> Pendulum {
        Pendulum::new(DVec3::ZERO, length, amplitude, DVec3::Z, damping, G)
    }

    fn pendulum_motion(amplitude: f64, damping: f64) -> Motion {
        Motion::Pendulum {
            pivot: DVec3::new(1.0, 4.0, -2.0),
            length: 1.5,
            amplitude,
            plane_normal: DVec3::Z,
            damping,
            gravity: G,
        }
    }

    fn light(kind: LightKind, motion: Option<Motion>, aim_at: Option<DVec3>) -> Light {
        Light {
            kind,
            position: DVec3::new(2.0, 3.0, 4.0),
            direction: DVec3::NEG_Y,
            ambient: DVec3::ZERO,
            diffuse: DVec3::ONE,
            specular: DVec3::ONE,
            attenuation: DVec3::X,
            cutoff: 30.0,
            exponent: 0.0,
            aim_at,
            motion,
        }
    }

    /// The grid states up to `t_end`, one per step (step k at time k h).
    fn grid(p: &Pendulum, t_end: f64) -> Vec<PendulumState> {
        let n = (t_end / p.step()).ceil() as usize;
        let mut s = p.initial();
        let mut out = vec![s];
        for _ in 0..n {
            s = p.advance(s, 1);
            out.push(s);
        }
        out
    }

    /// Times where theta crosses zero downwards, each refined inside its step by the cubic Hermite
    /// interpolant of (theta, omega) at the step's ends (error O(h^4)).
    fn downward_zero_crossings(p: &Pendulum, states: &[PendulumState]) -> Vec<f64> {
        let h = p.step();
        let mut out = Vec::new();
        for (k, w) in states.windows(2).enumerate() {
            let (a, b) = (w[0], w[1]);
            if a.theta > 0.0 && b.theta <= 0.0 {
                let hermite = |s: f64| {
                    let (s2, s3) = (s * s, s * s * s);
                    (2.0 * s3 - 3.0 * s2 + 1.0) * a.theta
                        + (s3 - 2.0 * s2 + s) * h * a.omega
                        + (-2.0 * s3 + 3.0 * s2) * b.theta
                        + (s3 - s2) * h * b.omega
                };
                let (mut lo, mut hi) = (0.0, 1.0);
                for _ in 0..60 {
                    let mid = 0.5 * (lo + hi);
                    if hermite(mid) > 0.0 {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                out.push((k as f64 + 0.5 * (lo + hi)) * h);
            }
        }
        out
    }

    fn measured_period(p: &Pendulum, periods: f64, expected: f64) -> f64 {
        let states = grid(p, periods * expected);
        let z = downward_zero_crossings(p, &states);
        assert!(z.len() >= 3, "only {} crossings", z.len());
        (z[z.len() - 1] - z[0]) / (z.len() - 1) as f64
    }

    // --- orbit -------------------------------------------------------------------------------

    /// SPEC section 2 written out literally, with its own reference direction.
    fn spec_orbit(c: DVec3, axis: DVec3, r: f64, period: f64, phase: f64, t: f64) -> DVec3 {
        let a = axis.normalize();
        let e = if a.cross(DVec3::X).length() < 1e-12 {
            DVec3::Z
        } else {
            (DVec3::X - a * a.dot(DVec3::X)).normalize()
        };
        let phi = (phase + 360.0 * t / period).to_radians();
        c + r * (phi.cos() * e + phi.sin() * a.cross(e))
    }

    #[test]
    fn orbit_matches_spec_formula() {
        let axes = [
            DVec3::Y,
            DVec3::NEG_Y,
            DVec3::Z,
            DVec3::X,
            DVec3::NEG_X,
            DVec3::new(1.0, 2.0, -0.5).normalize(),
            DVec3::new(-0.3, 0.1, 0.9).normalize(),
        ];
        for axis in axes {
            for (radius, period, phase) in [(3.0, 4.0, 0.0), (0.5, 0.7, 33.0), (10.0, 13.0, -400.0)]
            {
                let center = DVec3::new(0.5, 1.0, -2.0);
                let m = Motion::Orbit {
                    center,
                    axis,
                    radius,
                    period,
                    phase,
                };
                for i in -200..=2000 {
                    let t = i as f64 * 0.0437;
                    let want = spec_orbit(center, axis, radius, period, phase, t);
                    assert_close(position(&m, t), want, 1e-9 * radius, "orbit");
                }
            }
        }
    }

    #[test]
    fn orbit_axis_parallel_to_x_starts_on_z() {
        let m = Motion::Orbit {
            center: DVec3::ZERO,
            axis: DVec3::X,
            radius: 2.0,
            period: 8.0,
            phase: 0.0,
        };
        assert_close(position(&m, 0.0), 2.0 * DVec3::Z, 1e-15, "t = 0");
        // A quarter turn later: axis x e = x cross z = -y.
        assert_close(position(&m, 2.0), -2.0 * DVec3::Y, 1e-12, "quarter");
        // An axis a hair off x still gets a reference direction perpendicular to it.
        let axis = DVec3::new(1.0, 1e-12, 0.0).normalize();
        let e = orbit_reference(axis);
        assert!(e.dot(axis).abs() < 1e-15 && (e.length() - 1.0).abs() < 1e-15);
    }

    #[test]
    fn orbit_is_counter_clockwise_about_axis() {
        for axis in [DVec3::Y, DVec3::X, DVec3::new(0.2, -0.7, 0.4).normalize()] {
            let center = DVec3::new(1.0, 2.0, 3.0);
            let m = Motion::Orbit {
                center,
                axis,
                radius: 1.0,
                period: 3.0,
                phase: 10.0,
            };
            for i in 0..100 {
                let t = i as f64 * 0.1;
                let a = position(&m, t) - center;
                let b = position(&m, t + 0.01) - center;
                assert!(a.cross(b).dot(axis) > 0.0, "clockwise at t = {t}");
                assert!(a.dot(axis).abs() < 1e-12, "left the plane");
                assert!((a.length() - 1.0).abs() < 1e-12, "radius");
            }
        }
        // The orbit seen from above (+y) moves from +x towards -z, i.e. counter-clockwise.
        let m = Motion::Orbit {
            center: DVec3::ZERO,
            axis: DVec3::Y,
            radius: 1.0,
            period: 4.0,
            phase: 0.0,
        };
        assert_close(position(&m, 1.0), DVec3::NEG_Z, 1e-12, "quarter about y");
    }

    // --- path --------------------------------------------------------------------------------

    fn square() -> Vec<DVec3> {
        vec![
            DVec3::new(0.0, 1.0, 0.0),
            DVec3::new(2.0, 1.0, 0.0),
            DVec3::new(2.0, 1.5, 2.0),
            DVec3::new(0.0, 1.0, 2.0),
            DVec3::new(-1.0, 0.5, 1.0),
        ]
    }

    fn path(interpolation: Interpolation, looped: bool) -> Motion {
        Motion::Path {
            points: square(),
            period: 3.0,
            interpolation,
            looped,
        }
    }

    const BOTH: [Interpolation; 2] = [Interpolation::Linear, Interpolation::CatmullRom];

    #[test]
    fn path_reaches_knots_exactly_at_their_times() {
        let pts = square();
        let k = pts.len();
        for interpolation in BOTH {
            let m = path(interpolation, true);
            for (j, &p) in pts.iter().enumerate() {
                let t = j as f64 * (3.0 / k as f64);
                assert_eq!(position(&m, t), p, "loop {interpolation:?} knot {j}");
                for turns in [-3.0, 1.0, 7.0] {
                    assert_close(position(&m, t + turns * 3.0), p, 1e-12, "later turn");
                }
            }
            // The last segment returns to the first point.
            assert_eq!(position(&m, 3.0), pts[0]);
            let m = path(interpolation, false);
            for (j, &p) in pts.iter().enumerate() {
                let t = j as f64 * (3.0 / (k - 1) as f64);
                assert_eq!(position(&m, t), p, "no loop {interpolation:?} knot {j}");
            }
        }
    }

    #[test]
    fn path_without_loop_holds_its_ends() {
        let pts = square();
        for interpolation in BOTH {
            let m = path(interpolation, false);
            for t in [3.0, 3.0001, 4.5, 1e4] {
                assert_eq!(position(&m, t), pts[pts.len() - 1]);
            }
            for t in [0.0, -0.1, -1e4] {
                assert_eq!(position(&m, t), pts[0]);
            }
        }
    }

    #[test]
    fn path_is_continuous() {
        for interpolation in BOTH {
            for looped in [true, false] {
                let m = path(interpolation, looped);
                let dt = 1e-4;
                // Speeds here stay below 20 units per second, so a step of dt moves less than 2e-3.
                let mut prev = position(&m, -1.0);
                for i in 1..=(8.0 / dt) as usize {
                    let t = -1.0 + i as f64 * dt;
                    let p = position(&m, t);
                    assert!((p - prev).length() < 2e-3, "jump at t = {t}");
                    prev = p;
                }
                // Both sides of every knot time (and of the wrap) agree.
                for j in 0..=5 {
                    let t = j as f64 * 0.6;
                    let l = position(&m, t - 1e-9);
                    let r = position(&m, t + 1e-9);
                    assert!(
                        (l - r).length() < 1e-7,
                        "{interpolation:?} {looped} knot {j}"
                    );
                }
            }
        }
    }

    #[test]
    fn path_interpolates_between_knots() {
        let pts = square();
        let m = path(Interpolation::Linear, true);
        // Halfway through segment 1 (t = 0.9 with 5 knots over 3 s).
        assert_close(
            position(&m, 0.9),
            0.5 * (pts[1] + pts[2]),
            1e-12,
            "linear mid",
        );
        // Uniform Catmull-Rom at the middle of a segment: (-p0 + 9 p1 + 9 p2 - p3) / 16.
        let m = path(Interpolation::CatmullRom, true);
        let want = (-pts[0] + 9.0 * pts[1] + 9.0 * pts[2] - pts[3]) / 16.0;
        assert_close(position(&m, 0.9), want, 1e-12, "catmull-rom mid");
        let want = (-pts[3] + 9.0 * pts[4] + 9.0 * pts[0] - pts[1]) / 16.0;
        assert_close(position(&m, 2.7), want, 1e-12, "catmull-rom wrap");
        // Reflected end knots: a two-point path is the same straight line either way.
        let two = |interpolation| Motion::Path {
            points: vec![DVec3::ZERO, DVec3::new(1.0, 2.0, 3.0)],
            period: 2.0,
            interpolation,
            looped: false,
        };
        for i in 0..=20 {
            let t = i as f64 * 0.1;
            let a = position(&two(Interpolation::Linear), t);
            let b = position(&two(Interpolation::CatmullRom), t);
            assert_close(a, b, 1e-12, "two-point path");
        }
    }

    #[test]
    fn path_degenerate_inputs_are_total() {
        let one = Motion::Path {
            points: vec![DVec3::ONE],
            period: 1.0,
            interpolation: Interpolation::CatmullRom,
            looped: true,
        };
        assert_eq!(position(&one, 0.3), DVec3::ONE);
        let none = Motion::Path {
            points: vec![],
            period: 1.0,
            interpolation: Interpolation::Linear,
            looped: false,
        };
        assert_eq!(position(&none, 0.3), DVec3::ZERO);
        // A tiny negative time wraps to the end of the loop, which is the first knot again.
        let m = path(Interpolation::Linear, true);
        assert_close(position(&m, -1e-300), square()[0], 1e-12, "tiny negative");
    }

    // --- pendulum ----------------------------------------------------------------------------

    #[test]
    fn elliptic_k_known_values() {
        assert!((elliptic_k(0.0) - std::f64::consts::FRAC_PI_2).abs() < 1e-15);
        // K(1 / sqrt 2) = Gamma(1/4)^2 / (4 sqrt(pi)).
        assert!((elliptic_k(0.5f64.sqrt()) - 1.854_074_677_301_372).abs() < 1e-14);
    }

    #[test]
    fn small_amplitude_period_is_small_angle_period() {
        for length in [1.0, 0.25] {
            let p = pendulum(length, 1.0, 0.0);
            let t0 = p.small_angle_period();
            let t = measured_period(&p, 20.0, t0);
            assert!(((t - t0) / t0).abs() < 1e-3, "{t} vs {t0}");
            // And, much tighter, the exact period (1 degree lengthens it by 2e-5).
            let exact = exact_period(p.w2(), 1f64.to_radians());
            assert!(((t - exact) / exact).abs() < 1e-6, "{t} vs {exact}");
        }
    }

    #[test]
    fn large_amplitude_period_is_elliptic() {
        for amplitude in [90.0, 170.0, 179.0] {
            let p = pendulum(1.0, amplitude, 0.0);
            let exact = exact_period(p.w2(), amplitude.to_radians());
            let t = measured_period(&p, 20.0, exact);
            assert!(
                ((t - exact) / exact).abs() < 1e-3,
                "{amplitude}: {t} vs {exact}"
            );
            // It is not the small-angle formula: 170 degrees swings 2.4 times slower.
            assert!(t > 1.1 * p.small_angle_period());
        }
    }

    #[test]
    fn undamped_energy_does_not_drift() {
        for amplitude in [30.0, 170.0, 179.5] {
            let p = pendulum(2.0, amplitude, 0.0);
            let e0 = p.energy(p.initial());
            let periods = 100.0 * exact_period(p.w2(), amplitude.to_radians());
            let worst = grid(&p, periods)
                .iter()
                .map(|s| ((p.energy(*s) - e0) / e0).abs())
                .fold(0.0, f64::max);
            assert!(worst < 1e-3, "{amplitude}: energy off by {worst}");
            // Released below the top, it never goes over.
            assert!(grid(&p, periods)
                .iter()
                .all(|s| s.theta.abs() <= amplitude.to_radians() + 1e-9));
        }
    }

    #[test]
    fn damped_small_swing_follows_the_analytic_envelope() {
        // For theta'' + c theta' + w0^2 theta = 0, theta^2 + ((omega + c theta / 2) / wd)^2 is the
        // squared envelope, theta0^2 (w0 / wd)^2 exp(-c t).
        let c = 0.3;
        let theta0 = 0.5f64.to_radians();
        let p = pendulum(1.0, 0.5, c);
        assert_eq!(p.scheme(), Scheme::Suzuki4);
        let w0 = p.w2().sqrt();
        let wd = (p.w2() - 0.25 * c * c).sqrt();
        for (k, s) in grid(&p, 10.0 * p.small_angle_period()).iter().enumerate() {
            let t = k as f64 * p.step();
            let env = (s.theta.powi(2) + ((s.omega + 0.5 * c * s.theta) / wd).powi(2)).sqrt();
            let want = theta0 * w0 / wd * (-0.5 * c * t).exp();
            assert!((env / want - 1.0).abs() < 1e-3, "t = {t}: {env} vs {want}");
            // And the whole swing, against the linear solution (nonlinearity at 0.5 degrees shifts
            // the phase by about 3e-4 radians over these ten periods).
            let lin =
                theta0 * (-0.5 * c * t).exp() * ((wd * t).cos() + 0.5 * c / wd * (wd * t).sin());
            assert!((s.theta - lin).abs() < 1e-3 * theta0, "t = {t}");
        }
    }

    #[test]
    fn stiff_pendulum_at_25_fps_is_stable_and_accurate() {
        let p = pendulum(0.001, 60.0, 0.0);
        let frame = 1.0 / 25.0;
        assert!(p.small_angle_period() < 2.0 * frame, "not stiff");
        let fine = Pendulum::with_step(
            DVec3::ZERO,
            0.001,
            60.0,
            DVec3::Z,
            0.0,
            G,
            p.step() / 16.0,
            Scheme::Suzuki4,
        );
        let e0 = p.energy(p.initial());
        for k in 0..=100 {
            let t = k as f64 * frame;
            let s = p.state(t);
            assert!(
                s.theta.abs() <= 60f64.to_radians() + 1e-9,
                "unbounded at {t}"
            );
            assert!(((p.energy(s) - e0) / e0).abs() < 1e-4, "energy at {t}");
            assert_close(p.position(t), fine.position(t), 1e-4 * 0.001, "vs fine run");
        }
    }

    #[test]
    fn heavy_damping_settles_without_overshoot() {
        let p = pendulum(1.0, 90.0, 0.0);
        let w0 = p.w2().sqrt();
        // Just over critical (Suzuki), strongly overdamped and absurdly damped (damped leapfrog).
        for c in [2.5 * w0, 1e3, 1e6, 1e300] {
            let p = pendulum(1.0, 90.0, c);
            let mut prev = p.initial().theta;
            for k in 1..=400 {
                let t = k as f64 * 0.04;
                let theta = p.state(t).theta;
                assert!(theta.is_finite(), "NaN at c = {c}, t = {t}");
                assert!(theta >= 0.0, "overshoot at c = {c}, t = {t}");
                assert!(theta <= prev, "rose again at c = {c}, t = {t}");
                prev = theta;
            }
            let late = p.position(1e4);
            assert!(late.is_finite());
        }
        // Near critical damping it comes to rest at the bottom, exactly.
        let p = pendulum(1.0, 90.0, 2.5 * w0);
        assert_eq!(p.state(1e3).theta, 0.0);
        assert_eq!(p.position(1e3), DVec3::NEG_Y);
    }

    #[test]
    fn degenerate_pendulums_never_move_and_never_nan() {
        let start = |p: &Pendulum| p.position(0.0);
        for p in [
            pendulum(1.0, 0.0, 0.0),
            Pendulum::new(DVec3::ONE, 1.0, 40.0, DVec3::Z, 0.0, 0.0),
            Pendulum::new(DVec3::ONE, 1.0, 40.0, DVec3::Y, 0.3, G),
            Pendulum::new(DVec3::ONE, 1.0, 40.0, DVec3::NEG_Y, 0.0, G),
            Pendulum::new(DVec3::ONE, 0.0, 40.0, DVec3::Z, 0.0, G),
        ] {
            for t in [-1.0, 0.0, 0.5, 3.0, 1e4] {
                let q = p.position(t);
                assert!(q.is_finite());
                assert_eq!(q, start(&p));
            }
        }
        assert_eq!(pendulum(1.0, 0.0, 0.0).position(2.0), DVec3::NEG_Y);
        // Before release it hangs at its amplitude.
        let p = pendulum(1.0, 90.0, 0.0);
        assert_close(p.position(-3.0), DVec3::X, 1e-15, "before release");
    }

    #[test]
    fn tilted_plane_swings_in_its_plane_with_the_in_plane_gravity() {
        let n = DVec3::new(0.0, 0.6, 0.8);
        let pivot = DVec3::new(0.0, 5.0, 0.0);
        let p = Pendulum::new(pivot, 2.0, 50.0, n, 0.0, G);
        assert!((p.w2() - 0.8 * G / 2.0).abs() < 1e-12);
        for i in 0..50 {
            let q = p.position(i as f64 * 0.1);
            assert!((q - pivot).dot(n).abs() < 1e-12, "left its plane");
            assert!(((q - pivot).length() - 2.0).abs() < 1e-12, "rod stretched");
        }
    }

    #[test]
    fn issue15_undamped_times_reduce_modulo_the_exact_period() {
        // --time 1e300 ran forever: the pendulum was integrated from 0.
        let p = pendulum(2.0, 60.0, 0.0);
        let period = exact_period(p.w2(), 60f64.to_radians());
        let start = Instant::now();
        for t in [1e300, 1e9, 1e7, f64::MAX] {
            let s = p.state(t);
            assert!(s.theta.is_finite() && s.omega.is_finite(), "t = {t}");
            assert!(s.theta.abs() <= 60f64.to_radians() + 1e-9);
            assert_eq!(s, p.state_uncached(t), "cache-independent at {t}");
            assert_eq!(p.try_state(t), Ok(s));
        }
        assert!(start.elapsed().as_secs_f64() < 5.0, "bounded work");
        assert_eq!(p.horizon(), f64::INFINITY);
        // Periodic: whole periods later, the same state (up to the rounding of t + k P).
        for t in [0.3, 1.7] {
            assert_close(
                p.position(t + 3.0 * period),
                p.position(t),
                1e-9,
                "three periods on",
            );
            assert_close(p.position(t + period), p.position(t), 1e-9, "one period on");
        }
        // The integrator's own period matches the exact one, so the wrap is seamless.
        assert_close(
            p.position(period - 1e-9),
            p.position(0.0),
            1e-6,
            "just before the wrap",
        );
    }

    #[test]
    fn issue15_damped_pendulums_stop_at_the_step_cap_or_at_rest() {
        let p = pendulum(2.0, 60.0, 1e-5);
        let horizon = MAX_PENDULUM_STEPS as f64 * p.step();
        assert_eq!(p.horizon(), horizon);
        assert_eq!(p.try_state(1e300), Err(horizon));
        assert!(p.try_state(0.5 * horizon).is_ok());
        // Total and bounded even where it refuses: the last state simulated.
        assert!(p.state(1e300).theta.is_finite());
        let light = light(LightKind::Point, Some(pendulum_motion(30.0, 1e-5)), None);
        let e = check_time(std::slice::from_ref(&light), 1e300).expect_err("out of reach");
        assert_eq!(e.light, 0);
        assert!(e.to_string().contains("time 1e300 s"), "{e}");
        assert!(check_time(std::slice::from_ref(&light), 1.0).is_ok());
        // Damping that brings it to rest within the cap reaches every time.
        let p = pendulum(1.0, 60.0, 1.0);
        assert_eq!(p.horizon(), f64::INFINITY);
        assert_eq!(
            p.try_state(1e300),
            Ok(PendulumState {
                theta: 0.0,
                omega: 0.0
            })
        );
    }

    #[test]
    fn issue15_tiny_periods_and_huge_times_keep_orbits_and_paths_finite() {
        // (t / period) overflowed to infinity, whose remainder is NaN.
        let orbit = Motion::Orbit {
            center: DVec3::ZERO,
            axis: DVec3::Y,
            radius: 1.0,
            period: 1e-300,
            phase: 0.0,
        };
        let path = Motion::Path {
            points: vec![DVec3::ZERO, DVec3::X, DVec3::Y],
            period: 1e-300,
            interpolation: Interpolation::CatmullRom,
            looped: true,
        };
        for t in [1e10, 1e300, -1e300, f64::MAX] {
            assert!(position(&orbit, t).is_finite(), "orbit at {t}");
            assert!(position(&path, t).is_finite(), "path at {t}");
        }
    }

    #[test]
    fn pendulum_results_do_not_depend_on_query_order() {
        // An amplitude no other test uses, so this starts from a cold cache.
        let m = pendulum_motion(37.123_456, 0.01);
        let Some(p) = Pendulum::from_motion(&m) else {
            panic!("not a pendulum");
        };
        let mut times: Vec<f64> = (0..200).map(|k| k as f64 / 25.0).collect();
        times.extend([29.97, 100.0, 333.3, 1000.0, 2048.5, 4999.99]);
        let alone: Vec<u64> = times
            .iter()
            .map(|&t| p.state_uncached(t).theta.to_bits())
            .collect();
        let up: Vec<DVec3> = times.iter().map(|&t| position(&m, t)).collect();
        let down: Vec<DVec3> = times.iter().rev().map(|&t| position(&m, t)).collect();
        for (i, &t) in times.iter().enumerate() {
            let a = up[i];
            let b = down[times.len() - 1 - i];
            assert_eq!(
                a.to_array().map(f64::to_bits),
                b.to_array().map(f64::to_bits)
            );
            assert_eq!(p.state(t).theta.to_bits(), alone[i], "t = {t}");
            assert_eq!(a, p.position_at_angle(f64::from_bits(alone[i])));
        }
    }

    // --- pose --------------------------------------------------------------------------------

    #[test]
    fn pendulum_spot_points_along_the_rod() {
        let m = pendulum_motion(70.0, 0.0);
        let pivot = DVec3::new(1.0, 4.0, -2.0);
        let spot = light(LightKind::Spot, Some(m.clone()), None);
        for k in 0..100 {
            let t = k as f64 * 0.037;
            let posed = pose(&spot, t);
            let rod = (posed.position - pivot).normalize();
            assert_close(posed.direction, rod, 1e-12, "rod");
            assert!((posed.direction.length() - 1.0).abs() < 1e-12);
            assert_eq!(posed.position, position(&m, t));
        }
        // Released at +70 degrees from straight down, on the +x side.
        let d = pose(&spot, 0.0).direction;
        let a = 70f64.to_radians();
        assert_close(d, DVec3::new(a.sin(), -a.cos(), 0.0), 1e-15, "release");
        // aim_at wins over the rod.
        let target = DVec3::new(0.0, -1.0, 0.0);
        let aimed = light(LightKind::Spot, Some(m), Some(target));
        let posed = pose(&aimed, 0.3);
        assert_close(
            posed.direction,
            (target - posed.position).normalize(),
            1e-15,
            "aim",
        );
    }

    #[test]
    fn aim_at_and_its_fallback() {
        let orbit = Motion::Orbit {
            center: DVec3::ZERO,
            axis: DVec3::Y,
            radius: 3.0,
            period: 4.0,
            phase: 0.0,
        };
        let spot = light(LightKind::Spot, Some(orbit), Some(DVec3::ZERO));
        for k in 0..40 {
            let posed = pose(&spot, k as f64 * 0.1);
            assert_close(posed.direction, -posed.position.normalize(), 1e-15, "aim");
        }
        // Sitting on its target: the written direction, not NaN.
        let mut on_target = light(LightKind::Spot, None, Some(DVec3::new(2.0, 3.0, 4.0)));
        assert_eq!(pose(&on_target, 1.0).direction, DVec3::NEG_Y);
        on_target.aim_at = Some(DVec3::new(2.0, 3.0, 5.0));
        assert_eq!(pose(&on_target, 1.0).direction, DVec3::Z);
    }

    #[test]
    fn directional_lights_never_move_and_other_fields_pass_through() {
        let orbit = Motion::Orbit {
            center: DVec3::ZERO,
            axis: DVec3::Y,
            radius: 3.0,
            period: 4.0,
            phase: 0.0,
        };
        let sun = light(
            LightKind::Directional,
            Some(orbit.clone()),
            Some(DVec3::ZERO),
        );
        for t in [0.0, 1.0, 2.5] {
            let posed = pose(&sun, t);
            assert_eq!(posed.direction, sun.direction);
            assert_eq!(posed.position, sun.position);
        }
        let point = light(LightKind::Point, Some(orbit.clone()), None);
        let posed = pose(&point, 1.0);
        assert_eq!(posed.position, position(&orbit, 1.0));
        assert_eq!(posed.direction, point.direction);
        assert_eq!(posed.kind, LightKind::Point);
        assert_eq!(posed.attenuation, point.attenuation);
        assert_eq!(posed.cutoff, point.cutoff);
        let still = light(LightKind::Spot, None, None);
        assert_eq!(pose(&still, 7.0).position, still.position);
        assert_eq!(pose(&still, 7.0).direction, still.direction);
    }

    #[test]
    #[ignore = "timing study: cargo test --release -- --ignored --nocapture integrator_study"]
    fn print_integrator_study() {
        println!("{}", integrator_study_markdown(&integrator_study()));
    }
}
