//! `[[material]]` tables, the name index that objects and `back` resolve against, and the checks
//! that MTL materials must pass too.

use std::collections::HashMap;

use glam::DVec3;

use crate::scene::types::{Fresnel, Material, MAX_COLOUR};

use super::bounds::{components_in, Bound};
use super::walk::{closest, for_message, Ctx, Tbl, Val};
use super::{Result, SceneErrorKind};

const MATERIAL_KEYS: &[&str] = &[
    "name",
    "ambient",
    "diffuse",
    "specular",
    "shininess",
    "emission",
    "back",
    "reflectance",
    "ior",
    "kappa",
    "transparent",
    "transmittance",
    "fresnel",
];

/// The scene's material list while it is being built, with the name index for lookups.
pub(super) struct Materials {
    pub(super) list: Vec<Material>,
    /// `[[material]]` names to their index.
    names: HashMap<String, usize>,
    default: Option<usize>,
}

impl Materials {
    pub(super) fn parse(cx: &Ctx, tables: &[Tbl]) -> Result<Self> {
        let mut materials = Materials {
            list: Vec::with_capacity(tables.len()),
            names: HashMap::new(),
            default: None,
        };
        let mut first_use: Vec<Val> = Vec::new();
        let mut backs = Vec::new();
        for (index, t) in tables.iter().enumerate() {
            let (material, name_val, back) = parse_material(cx, t)?;
            if let Some(&previous) = materials.names.get(&material.name) {
                let previous_line = first_use
                    .get(previous)
                    .and_then(|v| v.span.as_ref())
                    .map(|s| format!(" (line {})", cx.position(s.start).0))
                    .unwrap_or_default();
                return Err(name_val.err(
                    cx,
                    SceneErrorKind::DuplicateMaterial,
                    format!(
                        "{} is already the name of material[{previous}]{previous_line}: \
                         material names must be unique",
                        name_val.shown(cx)
                    ),
                ));
            }
            materials.names.insert(material.name.clone(), index);
            materials.list.push(material);
            first_use.push(name_val);
            backs.push(back);
        }
        for (index, back) in backs.into_iter().enumerate() {
            if let Some((name, v)) = back {
                let target = materials.lookup(cx, &name, &v)?;
                if let Some(m) = materials.list.get_mut(index) {
                    m.back = Some(target);
                }
            }
        }
        Ok(materials)
    }

    pub(super) fn lookup(&self, cx: &Ctx, name: &str, v: &Val) -> Result<usize> {
        if let Some(&index) = self.names.get(name) {
            return Ok(index);
        }
        let candidates: Vec<&str> = self.list.iter().map(|m| m.name.as_str()).collect();
        let suggestion = closest(name, candidates.iter().copied());
        let hint = match (&suggestion, candidates.is_empty()) {
            (_, true) => " (the file defines no [[material]])".to_string(),
            (Some(s), _) => format!(": did you mean \"{}\"?", for_message(s)),
            (None, _) => {
                // Names are the file's text: escaped, and not all of 100k of them.
                let shown: Vec<String> =
                    candidates.iter().take(8).map(|c| for_message(c)).collect();
                let more = candidates.len().saturating_sub(shown.len());
                let more = if more > 0 {
                    format!(" and {more} more")
                } else {
                    String::new()
                };
                format!(" (defined: {}{more})", shown.join(", "))
            }
        };
        Err(v.err(
            cx,
            SceneErrorKind::UndefinedMaterial { suggestion },
            format!("{} names no [[material]]{hint}", v.shown(cx)),
        ))
    }

    pub(super) fn default_index(&mut self) -> usize {
        *self.default.get_or_insert_with(|| {
            self.list.push(Material::opengl_default("default"));
            self.list.len() - 1
        })
    }
}

type BackRef<'a> = Option<(String, Val<'a>)>;

fn parse_material<'a>(cx: &Ctx, t: &Tbl<'a>) -> Result<(Material, Val<'a>, BackRef<'a>)> {
    t.check_keys(cx, MATERIAL_KEYS)?;
    let name_val = t.val_opt(cx, "name")?.ok_or_else(|| {
        t.missing(
            cx,
            "name",
            "a material needs a name, which objects use to refer to it",
        )
    })?;
    let name = name_val.string(cx)?.to_string();
    let back = match t.val_opt(cx, "back")? {
        Some(v) => Some((v.string(cx)?.to_string(), v)),
        None => None,
    };
    let fraction = |key: &str| -> Result<Option<DVec3>> {
        match t.vec3_opt(cx, key)? {
            Some((c, v)) => {
                components_in(cx, &v, c, Bound::Incl(0.0), Bound::Incl(1.0), "a fraction")?;
                Ok(Some(c))
            }
            None => Ok(None),
        }
    };
    let reflectance = fraction("reflectance")?;
    let transmittance = fraction("transmittance")?.unwrap_or(DVec3::ONE);
    let ior = t.scalar_or_vec3_opt(cx, "ior", Bound::Excl(0.0))?;
    let kappa = t.scalar_or_vec3_opt(cx, "kappa", Bound::Incl(0.0))?;
    let transparent = t.boolean(cx, "transparent", false)?;
    if transparent {
        match &ior {
            Some((n, _)) if n.x == n.y && n.y == n.z => {}
            Some((_, v)) => {
                return Err(v.err(
                    cx,
                    SceneErrorKind::TransparentIor,
                    format!(
                        "{} differs per channel, but a transparent material refracts by \
                         one index: give a single number",
                        v.shown(cx)
                    ),
                ))
            }
            None => {
                let message = format!(
                    "{}.transparent = true needs a single scalar ior (refractive index, such \
                     as ior = 1.5)",
                    t.path
                );
                return Err(match t.val_opt(cx, "transparent")? {
                    Some(v) => v.err(cx, SceneErrorKind::TransparentIor, message),
                    None => t.error(cx, SceneErrorKind::TransparentIor, "ior", message),
                });
            }
        }
    }
    let material = Material {
        name,
        ambient: t.colour(cx, "ambient", DVec3::splat(0.2))?,
        diffuse: t.colour(cx, "diffuse", DVec3::splat(0.8))?,
        specular: t.colour(cx, "specular", DVec3::ZERO)?,
        shininess: t.num_in(
            cx,
            "shininess",
            0.0,
            Bound::Incl(0.0),
            Bound::Incl(10000.0),
            "",
        )?,
        emission: t.colour(cx, "emission", DVec3::ZERO)?,
        back: None,
        reflectance,
        ior: ior.map(|(n, _)| n),
        kappa: kappa.map(|(k, _)| k),
        transparent,
        transmittance,
        fresnel: t.choice(
            cx,
            "fresnel",
            Fresnel::Schlick,
            &[("schlick", Fresnel::Schlick), ("exact", Fresnel::Exact)],
        )?,
    };
    Ok((material, name_val, back))
}

/// Checks a material that came from an MTL file against the same rules as `[[material]]`, since
/// the renderer trusts every material in the scene. Returns what is wrong.
pub(super) fn check_mtl_material(m: &Material) -> std::result::Result<(), String> {
    let colour = |what: &str, c: DVec3, hi: f64| {
        if c.is_finite() && c.min_element() >= 0.0 && c.max_element() <= hi {
            Ok(())
        } else if hi.is_finite() {
            Err(format!("{what} {c} is out of range: allowed 0 to {hi:e}"))
        } else {
            Err(format!(
                "{what} {c} is out of range: allowed finite, 0 or more"
            ))
        }
    };
    colour("ambient (Ka)", m.ambient, MAX_COLOUR)?;
    colour("diffuse (Kd)", m.diffuse, MAX_COLOUR)?;
    colour("specular (Ks)", m.specular, MAX_COLOUR)?;
    colour("emission (Ke)", m.emission, MAX_COLOUR)?;
    colour("transmittance", m.transmittance, 1.0)?;
    if let Some(r) = m.reflectance {
        colour("reflectance", r, 1.0)?;
    }
    if let Some(k) = m.kappa {
        colour("kappa", k, f64::INFINITY)?;
    }
    if !(m.shininess.is_finite() && (0.0..=10000.0).contains(&m.shininess)) {
        return Err(format!(
            "shininess (Ns) {} is out of range: allowed 0 to 10000",
            m.shininess
        ));
    }
    if let Some(n) = m.ior {
        if !(n.is_finite() && n.min_element() > 0.0) {
            return Err(format!("ior (Ni) {n} is out of range: allowed more than 0"));
        }
    }
    if m.transparent && !matches!(m.ior, Some(n) if n.x == n.y && n.y == n.z) {
        return Err("it is transparent but has no single scalar ior (Ni)".to_string());
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::format::parse_scene;
    use crate::scene::format::testing::*;
    use crate::scene::obj::{ObjError, ObjMesh};
    use std::path::Path;

    #[test]
    fn material_names_must_be_unique_and_defined() {
        let e = fails(
            &with_camera("[[material]]\nname = \"gold\"\n[[material]]\nname = \"gold\"\n"),
            7,
            "material[1].name",
            "already the name of material[0] (line 5)",
        );
        assert!(matches!(e.kind(), SceneErrorKind::DuplicateMaterial));
        let e = fails(
            &with_camera(
                "[[material]]\nname = \"gold\"\n[[object]]\nsphere = {}\nmaterial = \"glod\"\n",
            ),
            8,
            "object[0].material",
            "names no [[material]]: did you mean \"gold\"?",
        );
        assert!(
            matches!(e.kind(), SceneErrorKind::UndefinedMaterial { suggestion: Some(s) } if s == "gold")
        );
        fails(
            &with_camera("[[material]]\nname = \"gold\"\nback = \"silver\"\n"),
            6,
            "material[0].back",
            "names no [[material]]",
        );
        fails(
            &with_camera("[[object]]\nplane = {}\nmaterial = \"x\"\n"),
            6,
            "object[0].material",
            "the file defines no [[material]]",
        );
    }

    #[test]
    fn transparent_needs_one_scalar_ior() {
        let e = fails(
            &with_camera("[[material]]\nname = \"glass\"\ntransparent = true\n"),
            6,
            "material[0].transparent",
            "needs a single scalar ior",
        );
        assert!(matches!(e.kind(), SceneErrorKind::TransparentIor));
        fails(
            &with_camera(
                "[[material]]\nname = \"glass\"\ntransparent = true\nior = [1.5, 1.5, 1.6]\n",
            ),
            7,
            "material[0].ior",
            "give a single number",
        );
        let s = parse(&with_camera(
            "[[material]]\nname = \"glass\"\ntransparent = true\nior = [1.5, 1.5, 1.5]\n",
        ))
        .expect("equal channels are one index");
        assert_eq!(s.materials[0].ior, Some(DVec3::splat(1.5)));
    }

    #[test]
    fn invalid_mtl_values_are_mesh_errors() {
        let bad = |_: &Path| -> std::result::Result<ObjMesh, ObjError> {
            Ok(ObjMesh {
                mesh: triangle_mesh(vec![Some(0)]),
                materials: vec![Material {
                    shininess: f64::NAN,
                    ..Material::opengl_default("shiny")
                }],
            })
        };
        let text = with_camera("[[object]]\nmesh = \"x.obj\"\n");
        let e = parse_scene(&text, Path::new(SCENE_FILE), &bad).expect_err("bad MTL");
        assert!(matches!(e.kind(), SceneErrorKind::Mesh(_)));
        assert_eq!(e.line(), Some(5));
        assert!(
            e.message()
                .contains("MTL material `shiny`: shininess (Ns) NaN"),
            "{e}"
        );
    }
}
