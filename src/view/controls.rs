//! What the keys and the mouse do, apart from the window: the key table, the animation clock
//! and the orbit camera. Kept free of winit and Vulkan so it is tested without a display.

use crate::scene::{Camera, Mode, Shading};
use glam::{DQuat, DVec3};

/// What a key does.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Action {
    /// Space: pause or run the animation.
    TogglePause,
    /// `,` and `.`: one frame back or forward (and pause).
    Step(i32),
    /// `]`: twice as fast.
    Faster,
    /// `[`: half as fast.
    Slower,
    /// R: the scene's camera again.
    ResetCamera,
    /// M: raster, hybrid, raytrace, raster, ...
    CycleMode,
    /// V: vertex or pixel shading.
    ToggleShading,
    /// S: shadows on or off.
    ToggleShadows,
    /// F12 or P: a screenshot.
    Screenshot,
    /// Escape or Q: end the session.
    Quit,
}

/// The key names [`key_action`] takes, for messages.
pub const KEY_NAMES: &str = "space, comma or `,`, period or `.`, `[`, `]`, R, M, V, S, F12, P, \
                             Escape, Q";

/// The action of a key, by the name winit gives it (`M`, `space`, `F12`, ...) or its character;
/// letters in either case.
pub fn key_action(name: &str) -> Option<Action> {
    let lower = name.to_ascii_lowercase();
    Some(match lower.as_str() {
        "space" | " " => Action::TogglePause,
        "comma" | "," => Action::Step(-1),
        "period" | "." => Action::Step(1),
        "]" | "bracketright" => Action::Faster,
        "[" | "bracketleft" => Action::Slower,
        "r" => Action::ResetCamera,
        "m" => Action::CycleMode,
        "v" => Action::ToggleShading,
        "s" => Action::ToggleShadows,
        "f12" | "p" => Action::Screenshot,
        "escape" | "q" => Action::Quit,
        _ => return None,
    })
}

/// The mode after `current` in the M cycle.
pub fn next_mode(current: Mode) -> Mode {
    match current {
        Mode::Raster | Mode::Auto => Mode::Hybrid,
        Mode::Hybrid => Mode::Raytrace,
        Mode::Raytrace => Mode::Raster,
    }
}

/// The other shading.
pub fn other_shading(s: Shading) -> Shading {
    match s {
        Shading::Vertex => Shading::Pixel,
        Shading::Pixel => Shading::Vertex,
    }
}

/// Speed factors the brackets step through: 1/16 to 16 times real time.
const SPEED_RANGE: (f64, f64) = (1.0 / 16.0, 16.0);

/// The animation's clock: scene time, paused or running at a speed.
#[derive(Clone, Debug, PartialEq)]
pub struct Clock {
    /// Seconds into the animation, in `[0, duration)`: the animation loops, as a viewer of a
    /// looping scene expects (and a damped pendulum stays within its reach).
    pub time: f64,
    /// Whether time stands still.
    pub paused: bool,
    /// Scene seconds per second of the session.
    pub speed: f64,
    fps: f64,
    duration: f64,
}

impl Clock {
    /// A clock at 0 for an animation of `duration` seconds at `fps`.
    pub fn new(fps: f64, duration: f64) -> Clock {
        Clock {
            time: 0.0,
            paused: false,
            speed: 1.0,
            fps,
            duration,
        }
    }

    fn wrap(&mut self) {
        if self.duration > 0.0 {
            self.time = self.time.rem_euclid(self.duration);
        }
    }

    /// A reloaded scene's frame rate and duration; the time, pause and speed stay.
    pub fn retime(&mut self, fps: f64, duration: f64) {
        self.fps = fps;
        self.duration = duration;
        self.wrap();
    }

    /// Moves time on by `seconds` of the session (unless paused).
    pub fn advance(&mut self, seconds: f64) {
        if !self.paused {
            self.time += seconds * self.speed;
            self.wrap();
        }
    }

    /// One animation frame: what a scripted session advances per redraw.
    pub fn frame_seconds(&self) -> f64 {
        1.0 / self.fps
    }

    /// Applies a clock key; returns whether it was one.
    pub fn apply(&mut self, action: Action) -> bool {
        match action {
            Action::TogglePause => self.paused = !self.paused,
            Action::Step(k) => {
                self.paused = true;
                // Onto the frame grid, then k frames on, so steps land on `render --frames` times.
                let frame = (self.time * self.fps).round() + f64::from(k);
                self.time = frame / self.fps;
                self.wrap();
            }
            Action::Faster => self.speed = (self.speed * 2.0).min(SPEED_RANGE.1),
            Action::Slower => self.speed = (self.speed / 2.0).max(SPEED_RANGE.0),
            _ => return false,
        }
        true
    }
}

/// The camera the mouse moves: the eye orbits the target, both pan, the distance zooms.
#[derive(Clone, Debug, PartialEq)]
pub struct Orbit {
    initial: Camera,
    /// The camera as it is now.
    pub camera: Camera,
}

/// Radians of orbit per pixel dragged.
const ORBIT_PER_PIXEL: f64 = 0.01;
/// The closest the view may come to the up axis, radians, so `up` never becomes parallel to it
/// (a scene with such a camera is invalid).
const POLE_MARGIN: f64 = 0.02;

impl Orbit {
    /// Starts at the scene's camera.
    pub fn new(camera: &Camera) -> Orbit {
        Orbit {
            initial: camera.clone(),
            camera: camera.clone(),
        }
    }

    /// Back to the scene's camera (R).
    pub fn reset(&mut self) {
        self.camera = self.initial.clone();
    }

    /// A new scene camera (after a reload): the orbit starts again from it.
    pub fn rebase(&mut self, camera: &Camera) {
        if *camera != self.initial {
            *self = Orbit::new(camera);
        }
    }

    /// Left drag: turns the eye about the target, `dx` about `up`, `dy` toward or away from it.
    pub fn orbit(&mut self, dx: f64, dy: f64) {
        let c = &mut self.camera;
        let up = c.up.normalize();
        let offset = c.eye - c.target;
        let yawed = DQuat::from_axis_angle(up, -dx * ORBIT_PER_PIXEL) * offset;
        let right = yawed.cross(up).normalize_or_zero();
        let polar = yawed.angle_between(up);
        let pitch = (-dy * ORBIT_PER_PIXEL).clamp(
            POLE_MARGIN - polar,
            std::f64::consts::PI - POLE_MARGIN - polar,
        );
        let turned = if right == DVec3::ZERO {
            yawed
        } else {
            DQuat::from_axis_angle(right, -pitch) * yawed
        };
        c.eye = c.target + turned;
    }

    /// Right or middle drag: moves eye and target together across the view, by as much as the
    /// point under the cursor at the target's distance moves (for a window `height` pixels tall).
    pub fn pan(&mut self, dx: f64, dy: f64, height: u32) {
        let c = &mut self.camera;
        let (_, right, up) = crate::scene::camera::basis(c);
        let distance = (c.target - c.eye).length();
        let per_pixel =
            2.0 * distance * (0.5 * c.fov_y.to_radians()).tan() / f64::from(height.max(1));
        let shift = (-dx * right + dy * up) * per_pixel;
        c.eye += shift;
        c.target += shift;
    }

    /// Wheel: `lines` up moves the eye toward the target (by 10 % a line), down away from it,
    /// never past `near` of it nor beyond half of `far`.
    pub fn zoom(&mut self, lines: f64) {
        let c = &mut self.camera;
        let offset = c.eye - c.target;
        let distance = offset.length();
        let wanted = distance * 0.9f64.powf(lines);
        let new = wanted
            .clamp(2.0 * c.near, 0.5 * c.far)
            .max(f64::MIN_POSITIVE);
        c.eye = c.target + offset * (new / distance);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn camera() -> Camera {
        Camera {
            eye: DVec3::new(0.0, 1.0, 5.0),
            target: DVec3::ZERO,
            up: DVec3::Y,
            fov_y: 45.0,
            near: 0.1,
            far: 100.0,
        }
    }

    #[test]
    fn every_key_named_in_the_help_has_an_action() {
        for name in [
            "space", ",", ".", "[", "]", "R", "m", "V", "s", "F12", "P", "Escape",
        ] {
            assert!(key_action(name).is_some(), "{name}");
        }
        assert_eq!(key_action("x"), None);
        assert_eq!(key_action("M"), Some(Action::CycleMode));
    }

    #[test]
    fn m_cycles_the_three_modes() {
        assert_eq!(next_mode(Mode::Raster), Mode::Hybrid);
        assert_eq!(next_mode(Mode::Hybrid), Mode::Raytrace);
        assert_eq!(next_mode(Mode::Raytrace), Mode::Raster);
    }

    #[test]
    fn the_clock_steps_on_the_frame_grid_and_loops() {
        let mut c = Clock::new(25.0, 4.0);
        c.advance(0.013);
        assert!((c.time - 0.013).abs() < 1e-12);
        c.apply(Action::Step(1));
        assert!(c.paused);
        assert_eq!(c.time, 1.0 / 25.0);
        c.advance(1.0);
        assert_eq!(c.time, 1.0 / 25.0, "paused time stands");
        c.apply(Action::Step(-2));
        assert!((c.time - (4.0 - 1.0 / 25.0)).abs() < 1e-12, "{}", c.time);
        c.apply(Action::TogglePause);
        c.apply(Action::Faster);
        c.advance(0.5);
        assert!(c.time < 4.0 && (c.time - (1.0 - 1.0 / 25.0)).abs() < 1e-9);
        for _ in 0..10 {
            c.apply(Action::Slower);
        }
        assert_eq!(c.speed, 1.0 / 16.0);
    }

    #[test]
    fn orbiting_keeps_the_distance_and_stops_short_of_the_pole() {
        let mut o = Orbit::new(&camera());
        let d = (o.camera.eye - o.camera.target).length();
        o.orbit(120.0, 0.0);
        assert!(((o.camera.eye - o.camera.target).length() - d).abs() < 1e-9);
        assert!((o.camera.eye.y - 1.0).abs() < 1e-9, "yaw keeps the height");
        o.orbit(0.0, 10_000.0);
        let polar = (o.camera.eye - o.camera.target).angle_between(DVec3::Y);
        assert!((POLE_MARGIN - 1e-9..0.1).contains(&polar), "{polar}");
        o.reset();
        assert_eq!(o.camera, camera());
    }

    #[test]
    fn pan_moves_eye_and_target_together_and_zoom_stays_in_range() {
        let mut o = Orbit::new(&camera());
        o.pan(10.0, 0.0, 100);
        assert!(
            o.camera.target.x < 0.0,
            "dragging right moves the scene right"
        );
        assert_eq!(
            o.camera.eye - o.camera.target,
            camera().eye - camera().target
        );
        o.zoom(1.0);
        let d = (o.camera.eye - o.camera.target).length();
        assert!((d - 0.9 * camera().eye.length()).abs() < 1e-9);
        o.zoom(1000.0);
        assert!(((o.camera.eye - o.camera.target).length() - 0.2).abs() < 1e-9);
        o.zoom(-1000.0);
        assert!(((o.camera.eye - o.camera.target).length() - 50.0).abs() < 1e-9);
    }
}
