//! The traced tests' shared stage, as scene-file text: a floor, a mirror wall behind it and balls
//! standing on the floor, under shadows, seen from in front and above. raytrace.rs, hybrid.rs,
//! stability_traced.rs and the precision study (tests/benches/precision_study.rs, which includes
//! this file by path) each set it up their own way through [`Stage`]'s fields; whatever a test
//! does not set is the one shared value. The text goes through the scene file parser, so a
//! placement is held to the same validation as a user's file.

#![allow(dead_code)]

use glam::DVec3;
use std::fmt::Write;

/// A ball on the stage, in the stage's own (unscaled, unmoved) coordinates.
#[derive(Clone, Copy, Debug)]
pub struct Ball {
    /// One of the stage's materials: `"glass"` or `"red"`.
    pub material: &'static str,
    pub center: [f64; 3],
    pub radius: f64,
    /// The tessellation for raster and hybrid; `None` leaves the parser's default.
    pub segments: Option<u32>,
}

impl Ball {
    /// The glass ball left of centre, in front of the wall.
    pub const GLASS: Ball = Ball {
        material: "glass",
        center: [-0.7, 0.7, 0.3],
        radius: 0.7,
        segments: None,
    };

    /// The red ball right of centre, nearer the wall.
    pub const RED: Ball = Ball {
        material: "red",
        center: [0.9, 0.7, -0.4],
        radius: 0.7,
        segments: None,
    };

    /// This ball tessellated into `segments`.
    pub fn segments(self, segments: u32) -> Ball {
        Ball {
            segments: Some(segments),
            ..self
        }
    }
}

/// The glass material, when the stage has one.
#[derive(Clone, Copy, Debug)]
pub struct Glass {
    pub ior: f64,
    /// A white highlight (specular 0.5, shininess 100) on the glass, or none.
    pub highlight: bool,
}

/// The stage and its camera, scaled by `scale` about the origin and then moved by `offset`
/// (positions, lengths and the clip planes alike, so the image stays the same).
///
/// Materials, in this order: `floor` (grey-beige, a soft highlight), `mirror` (0.8 reflectance),
/// `glass` where [`Stage::glass`] asks for it, `red`. Objects, in this order: a 10 x 10 floor at
/// y = 0, a 6 x 3 mirror wall facing +z at z = -2, then [`Stage::balls`].
#[derive(Clone, Debug)]
pub struct Stage {
    pub width: u32,
    pub height: u32,
    pub eye: [f64; 3],
    pub target: [f64; 3],
    /// The camera's near and far planes before scaling; `None` leaves the camera's defaults.
    pub clip: Option<(f64, f64)>,
    /// The grey ambient light.
    pub ambient: f64,
    /// `[render] mode`; `None` leaves the default (the tests that leave it set the mode on the
    /// parsed scene).
    pub mode: Option<&'static str>,
    pub max_depth: u32,
    /// The height of the wall's centre, before scaling.
    pub wall_y: f64,
    pub glass: Option<Glass>,
    /// A white highlight (specular 0.5, shininess 40) on the red material, or none.
    pub red_highlight: bool,
    pub balls: Vec<Ball>,
    pub scale: f64,
    pub offset: DVec3,
}

impl Stage {
    /// The stage at `width` x `height` as most of its users see it: eye (0, 2, 5) looking at
    /// (0, 0.6, 0), near 0.1 and far 100, ambient 0.1, depth 6, the wall centred 1.5 high, a
    /// highlighted glass ball of index 1.5 and a highlighted red ball, unscaled and unmoved.
    pub fn new(width: u32, height: u32) -> Stage {
        Stage {
            width,
            height,
            eye: [0.0, 2.0, 5.0],
            target: [0.0, 0.6, 0.0],
            clip: Some((0.1, 100.0)),
            ambient: 0.1,
            mode: None,
            max_depth: 6,
            wall_y: 1.5,
            glass: Some(Glass {
                ior: 1.5,
                highlight: true,
            }),
            red_highlight: true,
            balls: vec![Ball::GLASS, Ball::RED],
            scale: 1.0,
            offset: DVec3::ZERO,
        }
    }

    /// The point `v` of the stage, scaled and moved, as a TOML array. `{:?}` of an f64 is the
    /// shortest text that reads back as the same number, and keeps an exponent TOML can read
    /// where `{}` would write a 20-digit integer.
    pub fn at(&self, v: [f64; 3]) -> String {
        let v = DVec3::from(v) * self.scale + self.offset;
        format!("[{:?}, {:?}, {:?}]", v.x, v.y, v.z)
    }

    /// The length `l` of the stage, scaled, as TOML.
    pub fn length(&self, l: f64) -> String {
        format!("{:?}", l * self.scale)
    }

    /// The key light: a point light above and right of the eye at (2, 4, 3); `intensity` (its
    /// diffuse and specular grey) where given, the default white where not. A caller may append
    /// more keys of this light's table (attenuation) to the text.
    pub fn key_light(&self, intensity: Option<f64>) -> String {
        let mut t = format!(
            "[[light]]\ntype = \"point\"\nposition = {}\n",
            self.at([2.0, 4.0, 3.0])
        );
        if let Some(i) = intensity {
            writeln!(
                t,
                "diffuse = [{i:?}, {i:?}, {i:?}]\nspecular = [{i:?}, {i:?}, {i:?}]"
            )
            .unwrap();
        }
        t
    }

    /// The scene file: this stage lit by `lights` (`[[light]]` tables, placed with [`Stage::at`]).
    pub fn toml(&self, lights: &str) -> String {
        let mut t = String::new();
        let w = &mut t;
        writeln!(
            w,
            "[output]\nwidth = {}\nheight = {}",
            self.width, self.height
        )
        .unwrap();
        writeln!(w, "background = [0.2, 0.3, 0.5]").unwrap();
        writeln!(
            w,
            "[camera]\neye = {}\ntarget = {}",
            self.at(self.eye),
            self.at(self.target)
        )
        .unwrap();
        if let Some((near, far)) = self.clip {
            writeln!(
                w,
                "near = {}\nfar = {}",
                self.length(near),
                self.length(far)
            )
            .unwrap();
        }
        let a = self.ambient;
        writeln!(w, "[lighting]\nambient = [{a:?}, {a:?}, {a:?}]").unwrap();
        writeln!(w, "[render]").unwrap();
        if let Some(mode) = self.mode {
            writeln!(w, "mode = \"{mode}\"").unwrap();
        }
        writeln!(w, "shadows = true\nmax_depth = {}", self.max_depth).unwrap();
        w.push_str(lights);
        w.push_str(
            "[[material]]\nname = \"floor\"\ndiffuse = [0.7, 0.7, 0.6]\nspecular = [0.3, 0.3, 0.3]\n\
             shininess = 20\n\
             [[material]]\nname = \"mirror\"\ndiffuse = [0.05, 0.05, 0.05]\n\
             reflectance = [0.8, 0.8, 0.8]\n",
        );
        if let Some(g) = self.glass {
            writeln!(w, "[[material]]\nname = \"glass\"\ndiffuse = [0, 0, 0]").unwrap();
            if g.highlight {
                writeln!(w, "specular = [0.5, 0.5, 0.5]\nshininess = 100").unwrap();
            }
            writeln!(w, "ior = {:?}\ntransparent = true", g.ior).unwrap();
        }
        writeln!(w, "[[material]]\nname = \"red\"\ndiffuse = [0.8, 0.1, 0.1]").unwrap();
        if self.red_highlight {
            writeln!(w, "specular = [0.5, 0.5, 0.5]\nshininess = 40").unwrap();
        }
        let (ten, six, three) = (self.length(10.0), self.length(6.0), self.length(3.0));
        writeln!(
            w,
            "[[object]]\nplane = {{ center = {}, normal = [0, 1, 0], size = [{ten}, {ten}] }}\n\
             material = \"floor\"",
            self.at([0.0, 0.0, 0.0])
        )
        .unwrap();
        writeln!(
            w,
            "[[object]]\nplane = {{ center = {}, normal = [0, 0, 1], size = [{six}, {three}] }}\n\
             material = \"mirror\"",
            self.at([0.0, self.wall_y, -2.0])
        )
        .unwrap();
        for b in &self.balls {
            let segments = b
                .segments
                .map_or(String::new(), |n| format!(", segments = {n}"));
            writeln!(
                w,
                "[[object]]\nsphere = {{ center = {}, radius = {}{segments} }}\nmaterial = \"{}\"",
                self.at(b.center),
                self.length(b.radius),
                b.material
            )
            .unwrap();
        }
        t
    }
}

/// The fill light of the stage's raytrace and precision-study setups: directional, from above,
/// left and behind the eye, a grey of 0.3.
pub const FILL_LIGHT: &str =
    "[[light]]\ntype = \"directional\"\ndirection = [-0.4, -1, -0.2]\ndiffuse = [0.3, 0.3, 0.3]\n";

/// The shipped scene `assets/scenes/NAME.toml`, as its file has it.
pub fn shipped(name: &str) -> lampa::Scene {
    let path = format!("{}/assets/scenes/{name}.toml", env!("CARGO_MANIFEST_DIR"));
    lampa::scene::load_scene(path.as_ref()).unwrap()
}

/// Loads `text` as a scene file, with `files` (name, contents) written beside it.
pub fn scene_file(text: &str, files: &[(&str, &str)]) -> lampa::Scene {
    let dir = tempfile::tempdir().unwrap();
    for (name, contents) in files {
        std::fs::write(dir.path().join(name), contents).unwrap();
    }
    let path = dir.path().join("scene.toml");
    std::fs::write(&path, text).unwrap();
    lampa::scene::load_scene(&path).unwrap()
}
