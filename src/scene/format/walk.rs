//! The generic walk over `toml_edit`'s spanned tree: tables, items and values that carry their
//! dotted key path and byte span, so that every error can say where it is and what was written.

use std::ops::Range;
use std::path::Path;

use glam::DVec3;
use toml_edit::{Item, TableLike, Value};

use super::bounds::{components_in, describe_range, nonzero, Bound};
use super::{Result, SceneError, SceneErrorKind};
use crate::scene::types::{MAX_COLOUR, MAX_COLOUR_REASON};

/// Where the text is: turns byte offsets into 1-based line and column, and builds errors.
pub(super) struct Ctx<'a> {
    file: &'a Path,
    text: &'a str,
    line_starts: Vec<usize>,
}

impl<'a> Ctx<'a> {
    pub(super) fn new(file: &'a Path, text: &'a str) -> Self {
        let line_starts = std::iter::once(0)
            .chain(text.match_indices('\n').map(|(i, _)| i + 1))
            .collect();
        Ctx {
            file,
            text,
            line_starts,
        }
    }

    /// 1-based line and column (in characters, so that editors agree) of a byte offset.
    pub(super) fn position(&self, offset: usize) -> (usize, usize) {
        let offset = offset.min(self.text.len());
        let line = self.line_starts.partition_point(|&start| start <= offset);
        let start = line
            .checked_sub(1)
            .and_then(|i| self.line_starts.get(i))
            .copied()
            .unwrap_or(0);
        let column = self
            .text
            .get(start..offset)
            .map_or(offset - start, |s| s.chars().count());
        (line.max(1), column + 1)
    }

    pub(super) fn error(
        &self,
        kind: SceneErrorKind,
        span: Option<&Range<usize>>,
        key: &str,
        message: String,
    ) -> SceneError {
        let position = span.map(|s| self.position(s.start));
        SceneError::new(kind, self.file, position, key, message)
    }

    /// The value as written, whitespace collapsed and cut short, for messages.
    pub(super) fn snippet(&self, span: Option<&Range<usize>>) -> Option<String> {
        let raw = self.text.get(span?.clone())?;
        Some(for_message(
            &raw.split_whitespace().collect::<Vec<_>>().join(" "),
        ))
    }
}

/// Text from the scene file made safe to echo in a one-paragraph message: control characters and
/// invisible or direction-changing format characters (bidirectional overrides and isolates,
/// zero-width characters, the byte-order mark) are written as `\u{..}` escapes, so a message
/// cannot be reordered or hidden on a terminal, and anything past 60 characters is cut short
/// (issue 15: a 5 MB unknown key was echoed whole).
pub(super) fn for_message(text: &str) -> String {
    const MAX_CHARS: usize = 60;
    let mut out = String::new();
    for (i, c) in text.chars().enumerate() {
        if i == MAX_CHARS - 3 && text.chars().nth(MAX_CHARS).is_some() {
            out.push_str("...");
            break;
        }
        let invisible = matches!(
            c,
            '\u{00ad}'
                | '\u{061c}'
                | '\u{180e}'
                | '\u{200b}'..='\u{200f}'
                | '\u{2028}'..='\u{202e}'
                | '\u{2060}'..='\u{2069}'
                | '\u{feff}'
        );
        if c.is_control() || invisible {
            out.push_str(&c.escape_unicode().to_string());
        } else {
            out.push(c);
        }
    }
    out
}

/// A table (header, inline or dotted) with its key path.
pub(super) struct Tbl<'a> {
    pub(super) table: &'a dyn TableLike,
    pub(super) path: String,
    pub(super) span: Option<Range<usize>>,
}

/// An item in a table: a value or a sub-table.
#[derive(Clone)]
pub(super) struct Node<'a> {
    pub(super) item: &'a Item,
    pub(super) path: String,
    pub(super) span: Option<Range<usize>>,
}

/// A value (a table entry or an array element) with its key path.
#[derive(Clone)]
pub(super) struct Val<'a> {
    pub(super) value: &'a Value,
    pub(super) path: String,
    pub(super) span: Option<Range<usize>>,
}

pub(super) fn join_path(parent: &str, key: &str) -> String {
    if parent.is_empty() {
        key.to_string()
    } else if key.is_empty() {
        parent.to_string()
    } else {
        format!("{parent}.{key}")
    }
}

pub(super) fn a_type(item: &Item) -> &'static str {
    match item {
        Item::None => "nothing",
        Item::Table(_) => "a table",
        Item::ArrayOfTables(_) => "an array of tables",
        Item::Value(v) => a_value_type(v),
    }
}

pub(super) fn a_value_type(v: &Value) -> &'static str {
    match v {
        Value::String(_) => "a string",
        Value::Integer(_) => "an integer",
        Value::Float(_) => "a float",
        Value::Boolean(_) => "a boolean",
        Value::Datetime(_) => "a date-time",
        Value::Array(_) => "an array",
        Value::InlineTable(_) => "an inline table",
    }
}

/// The candidate most like `word`, if any is close enough to be a plausible typo.
pub(super) fn closest<'c>(word: &str, candidates: impl Iterator<Item = &'c str>) -> Option<String> {
    let lower = word.to_lowercase();
    candidates
        .map(|c| (strsim::jaro_winkler(&lower, &c.to_lowercase()), c))
        .filter(|&(score, _)| score >= 0.8)
        .max_by(|a, b| a.0.total_cmp(&b.0))
        .map(|(_, c)| c.to_string())
}

pub(super) fn quoted_list(items: &[&str]) -> String {
    let quoted: Vec<String> = items.iter().map(|s| format!("\"{s}\"")).collect();
    match quoted.split_last() {
        None => String::new(),
        Some((last, [])) => last.clone(),
        Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
    }
}

impl<'a> Tbl<'a> {
    pub(super) fn child(&self, key: &str) -> String {
        join_path(&self.path, key)
    }

    pub(super) fn error(
        &self,
        cx: &Ctx,
        kind: SceneErrorKind,
        key: &str,
        message: String,
    ) -> SceneError {
        cx.error(kind, self.span.as_ref(), &self.child(key), message)
    }

    pub(super) fn missing(&self, cx: &Ctx, key: &str, why: &str) -> SceneError {
        let message = if key.is_empty() {
            format!("{}: {why}", self.path)
        } else {
            format!("{} is missing: {why}", self.child(key))
        };
        self.error(cx, SceneErrorKind::MissingKey, key, message)
    }

    pub(super) fn check_keys(&self, cx: &Ctx, allowed: &[&str]) -> Result<()> {
        for (key, _) in self.table.iter() {
            if allowed.contains(&key) {
                continue;
            }
            let span = self.table.key(key).and_then(|k| k.span());
            let suggestion = closest(key, allowed.iter().copied());
            let place = if self.path.is_empty() {
                "at the top level".to_string()
            } else {
                format!("in {}", self.path)
            };
            let hint = match &suggestion {
                Some(s) => format!(": did you mean `{s}`?"),
                None => String::new(),
            };
            let message = format!(
                "unknown key `{}` {place}{hint} (allowed: {})",
                for_message(key),
                allowed.join(", ")
            );
            return Err(cx.error(
                SceneErrorKind::UnknownKey { suggestion },
                span.as_ref(),
                &self.child(key),
                message,
            ));
        }
        Ok(())
    }

    pub(super) fn node(&self, key: &str) -> Option<Node<'a>> {
        let (k, item) = self.table.get_key_value(key)?;
        if item.is_none() {
            return None;
        }
        Some(Node {
            item,
            path: self.child(key),
            span: item.span().or_else(|| k.span()),
        })
    }

    pub(super) fn val_opt(&self, cx: &Ctx, key: &str) -> Result<Option<Val<'a>>> {
        self.node(key).map(|n| n.value(cx)).transpose()
    }

    /// A value that must be present, though it has no meaningful default.
    pub(super) fn required_val(&self, cx: &Ctx, key: &str, why: &str) -> Result<Val<'a>> {
        self.val_opt(cx, key)?
            .ok_or_else(|| self.missing(cx, key, why))
    }

    pub(super) fn vec3_opt(&self, cx: &Ctx, key: &str) -> Result<Option<(DVec3, Val<'a>)>> {
        match self.val_opt(cx, key)? {
            Some(v) => Ok(Some((v.vec3(cx, "[x, y, z]")?, v))),
            None => Ok(None),
        }
    }

    pub(super) fn vec3_or(&self, cx: &Ctx, key: &str, default: DVec3) -> Result<DVec3> {
        Ok(self.vec3_opt(cx, key)?.map_or(default, |(v, _)| v))
    }

    /// A direction, normalised after the zero-length check.
    pub(super) fn unit(&self, cx: &Ctx, key: &str, default: DVec3) -> Result<DVec3> {
        match self.vec3_opt(cx, key)? {
            Some((d, v)) => nonzero(cx, &v, d),
            None => Ok(default),
        }
    }

    pub(super) fn colour(&self, cx: &Ctx, key: &str, default: DVec3) -> Result<DVec3> {
        match self.val_opt(cx, key)? {
            Some(v) => {
                let c = v.vec3(cx, "[r, g, b]")?;
                components_in(
                    cx,
                    &v,
                    c,
                    Bound::Incl(0.0),
                    Bound::Incl(MAX_COLOUR),
                    MAX_COLOUR_REASON,
                )?;
                Ok(c)
            }
            None => Ok(default),
        }
    }

    /// One number (all three equal) or three, each within `lo` and unbounded above.
    pub(super) fn scalar_or_vec3_opt(
        &self,
        cx: &Ctx,
        key: &str,
        lo: Bound,
    ) -> Result<Option<(DVec3, Val<'a>)>> {
        let Some(v) = self.val_opt(cx, key)? else {
            return Ok(None);
        };
        let c = if v.value.is_array() {
            v.vec3(cx, "one number or three [r, g, b]")?
        } else {
            DVec3::splat(v.number(cx, "one number or three [r, g, b]")?)
        };
        components_in(cx, &v, c, lo, Bound::Open, "")?;
        Ok(Some((c, v)))
    }

    pub(super) fn num_in(
        &self,
        cx: &Ctx,
        key: &str,
        default: f64,
        lo: Bound,
        hi: Bound,
        unit: &str,
    ) -> Result<f64> {
        match self.val_opt(cx, key)? {
            Some(v) => v.in_range(cx, lo, hi, unit),
            None => Ok(default),
        }
    }

    pub(super) fn int_in(
        &self,
        cx: &Ctx,
        key: &str,
        default: u32,
        lo: u32,
        hi: u32,
        unit: &str,
    ) -> Result<u32> {
        let Some(v) = self.val_opt(cx, key)? else {
            return Ok(default);
        };
        let Value::Integer(i) = v.value else {
            return Err(v.wrong_type(cx, "an integer"));
        };
        let i = *i.value();
        match u32::try_from(i) {
            Ok(n) if (lo..=hi).contains(&n) => Ok(n),
            _ => Err(v.err(
                cx,
                SceneErrorKind::OutOfRange,
                format!(
                    "{} is out of range: {}",
                    v.shown(cx),
                    describe_range(Bound::Incl(lo.into()), Bound::Incl(hi.into()), unit)
                ),
            )),
        }
    }

    pub(super) fn boolean(&self, cx: &Ctx, key: &str, default: bool) -> Result<bool> {
        match self.val_opt(cx, key)? {
            Some(v) => match v.value {
                Value::Boolean(b) => Ok(*b.value()),
                _ => Err(v.wrong_type(cx, "true or false")),
            },
            None => Ok(default),
        }
    }

    pub(super) fn choice<T: Copy>(
        &self,
        cx: &Ctx,
        key: &str,
        default: T,
        options: &[(&str, T)],
    ) -> Result<T> {
        match self.val_opt(cx, key)? {
            Some(v) => v.choice(cx, key, options),
            None => Ok(default),
        }
    }

    /// An array of tables: `[[key]]` headers or an array of inline tables.
    pub(super) fn array(&self, cx: &Ctx, key: &str) -> Result<Vec<Tbl<'a>>> {
        let Some(node) = self.node(key) else {
            return Ok(Vec::new());
        };
        let path = |i: usize| format!("{}[{i}]", node.path);
        match node.item {
            Item::ArrayOfTables(tables) => Ok(tables
                .iter()
                .enumerate()
                .map(|(i, t)| Tbl {
                    table: t,
                    path: path(i),
                    span: t.span(),
                })
                .collect()),
            Item::Value(Value::Array(array)) => array
                .iter()
                .enumerate()
                .map(|(i, v)| match v {
                    Value::InlineTable(t) => Ok(Tbl {
                        table: t,
                        path: path(i),
                        span: t.span(),
                    }),
                    other => Err(cx.error(
                        SceneErrorKind::WrongType,
                        other.span().as_ref(),
                        &path(i),
                        format!(
                            "{}: expected a table, found {}",
                            path(i),
                            a_value_type(other)
                        ),
                    )),
                })
                .collect(),
            other => Err(node.err(
                cx,
                SceneErrorKind::WrongType,
                format!(
                    "{}: expected an array of tables ([[{key}]] sections), found {}",
                    node.path,
                    a_type(other)
                ),
            )),
        }
    }
}

impl<'a> Node<'a> {
    pub(super) fn err(&self, cx: &Ctx, kind: SceneErrorKind, message: String) -> SceneError {
        cx.error(kind, self.span.as_ref(), &self.path, message)
    }

    pub(super) fn value(&self, cx: &Ctx) -> Result<Val<'a>> {
        match self.item.as_value() {
            Some(value) => Ok(Val {
                value,
                path: self.path.clone(),
                span: self.span.clone(),
            }),
            None => Err(self.err(
                cx,
                SceneErrorKind::WrongType,
                format!(
                    "{}: expected a value, found {}",
                    self.path,
                    a_type(self.item)
                ),
            )),
        }
    }

    pub(super) fn table(&self, cx: &Ctx) -> Result<Tbl<'a>> {
        match self.item.as_table_like() {
            Some(table) => Ok(Tbl {
                table,
                path: self.path.clone(),
                span: self.span.clone(),
            }),
            None => Err(self.err(
                cx,
                SceneErrorKind::WrongType,
                format!(
                    "{}: expected a table, found {}",
                    self.path,
                    a_type(self.item)
                ),
            )),
        }
    }
}

impl<'a> Val<'a> {
    pub(super) fn err(&self, cx: &Ctx, kind: SceneErrorKind, message: String) -> SceneError {
        cx.error(kind, self.span.as_ref(), &self.path, message)
    }

    /// `path = value as written`, for messages.
    pub(super) fn shown(&self, cx: &Ctx) -> String {
        match cx.snippet(self.span.as_ref()) {
            Some(text) => format!("{} = {text}", self.path),
            None => self.path.clone(),
        }
    }

    pub(super) fn wrong_type(&self, cx: &Ctx, expected: &str) -> SceneError {
        self.err(
            cx,
            SceneErrorKind::WrongType,
            format!(
                "{}: expected {expected}, found {}",
                self.shown(cx),
                a_value_type(self.value)
            ),
        )
    }

    pub(super) fn element(&self, i: usize) -> Option<Val<'a>> {
        let value = self.value.as_array()?.get(i)?;
        Some(Val {
            value,
            path: format!("{}[{i}]", self.path),
            span: value.span(),
        })
    }

    pub(super) fn array(&self, cx: &Ctx, expected: &str) -> Result<Vec<Val<'a>>> {
        match self.value.as_array() {
            Some(a) => Ok((0..a.len()).filter_map(|i| self.element(i)).collect()),
            None => Err(self.wrong_type(cx, expected)),
        }
    }

    pub(super) fn number(&self, cx: &Ctx, expected: &str) -> Result<f64> {
        let x = match self.value {
            Value::Integer(i) => *i.value() as f64,
            Value::Float(f) => *f.value(),
            _ => return Err(self.wrong_type(cx, expected)),
        };
        if x.is_finite() {
            Ok(x)
        } else {
            Err(self.err(
                cx,
                SceneErrorKind::NonFinite,
                format!(
                    "{} is not a finite number: nan and inf are not allowed",
                    self.shown(cx)
                ),
            ))
        }
    }

    pub(super) fn in_range(&self, cx: &Ctx, lo: Bound, hi: Bound, unit: &str) -> Result<f64> {
        let x = self.number(cx, "a number")?;
        if lo.admits_above(x) && hi.admits_below(x) {
            Ok(x)
        } else {
            Err(self.err(
                cx,
                SceneErrorKind::OutOfRange,
                format!(
                    "{} is out of range: {}",
                    self.shown(cx),
                    describe_range(lo, hi, unit)
                ),
            ))
        }
    }

    /// Exactly three finite numbers; `shape` names them for messages (`[x, y, z]`).
    pub(super) fn vec3(&self, cx: &Ctx, shape: &str) -> Result<DVec3> {
        let expected = format!("3 numbers {shape}");
        let items = self.array(cx, &expected)?;
        if items.len() != 3 {
            return Err(self.err(
                cx,
                SceneErrorKind::WrongType,
                format!(
                    "{}: expected {expected}, found an array of {}",
                    self.shown(cx),
                    items.len()
                ),
            ));
        }
        let mut c = [0.0; 3];
        for (x, item) in c.iter_mut().zip(&items) {
            *x = item.number(cx, "a number")?;
        }
        Ok(DVec3::from_array(c))
    }

    pub(super) fn string(&self, cx: &Ctx) -> Result<&'a str> {
        match self.value {
            Value::String(s) => Ok(s.value().as_str()),
            _ => Err(self.wrong_type(cx, "a string")),
        }
    }

    pub(super) fn choice<T: Copy>(&self, cx: &Ctx, what: &str, options: &[(&str, T)]) -> Result<T> {
        let names: Vec<&str> = options.iter().map(|(name, _)| *name).collect();
        let written = match self.value {
            Value::String(s) => s.value().as_str(),
            _ => return Err(self.wrong_type(cx, &format!("one of {}", quoted_list(&names)))),
        };
        if let Some((_, value)) = options.iter().find(|(name, _)| *name == written) {
            return Ok(*value);
        }
        let suggestion = closest(written, names.iter().copied());
        let hint = match &suggestion {
            Some(s) => format!(" (did you mean \"{s}\"?)"),
            None => String::new(),
        };
        Err(self.err(
            cx,
            SceneErrorKind::UnknownValue { suggestion },
            format!(
                "{} is not a valid {what}: allowed {}{hint}",
                self.shown(cx),
                quoted_list(&names)
            ),
        ))
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::scene::format::testing::*;

    #[test]
    fn unknown_keys_suggest_the_closest() {
        let e = fails(
            &with_camera("[[material]]\nname = \"m\"\nshinyness = 3\n"),
            6,
            "material[0].shinyness",
            "did you mean `shininess`?",
        );
        assert!(
            matches!(e.kind(), SceneErrorKind::UnknownKey { suggestion: Some(s) } if s == "shininess")
        );
        assert_eq!(e.column(), Some(1));
        fails(
            &with_camera("[cammera]\n"),
            4,
            "cammera",
            "did you mean `camera`?",
        );
        fails(
            &with_camera("[[object]]\nsphere = { radus = 2 }\n"),
            5,
            "object[0].sphere.radus",
            "did you mean `radius`?",
        );
        let e = fails(
            &format!("zebra = 1\n{CAMERA}"),
            1,
            "zebra",
            "unknown key `zebra` at the top level",
        );
        assert!(matches!(
            e.kind(),
            SceneErrorKind::UnknownKey { suggestion: None }
        ));
        // Keys of another motion type are unknown too.
        fails(
            &with_camera(
                "[[light]]\ntype = \"point\"\nposition = [0, 0, 0]\n\
                 motion = { type = \"orbit\", center = [0, 0, 0], radius = 1, period = 1, length = 2 }\n",
            ),
            7,
            "light[0].motion.length",
            "unknown key `length`",
        );
    }

    #[test]
    fn wrong_types_are_named() {
        let e = fails(
            &with_camera("fov_y = \"wide\"\n"),
            4,
            "camera.fov_y",
            "expected a number, found a string",
        );
        assert!(matches!(e.kind(), SceneErrorKind::WrongType));
        fails(
            "[camera]\neye = [0, 1]\ntarget = [0, 0, 0]\n",
            2,
            "camera.eye",
            "expected 3 numbers [x, y, z], found an array of 2",
        );
        fails(
            "[camera]\neye = [0, \"1\", 2]\ntarget = [0, 0, 0]\n",
            2,
            "camera.eye[1]",
            "found a string",
        );
        fails(
            &with_camera("[output]\nwidth = 800.0\n"),
            5,
            "output.width",
            "expected an integer",
        );
        fails(
            &with_camera("[lighting]\ntwo_side = 1\n"),
            5,
            "lighting.two_side",
            "expected true or false",
        );
        fails(
            "camera = 3\n",
            1,
            "camera",
            "expected a table, found an integer",
        );
        fails(
            &with_camera("[light]\ntype = \"point\"\n"),
            4,
            "light",
            "expected an array of tables",
        );
        fails(
            &with_camera("[[material]]\nname = 3\n"),
            5,
            "material[0].name",
            "expected a string",
        );
    }

    #[test]
    fn non_finite_numbers_are_rejected() {
        let e = fails(
            &with_camera("near = nan\n"),
            4,
            "camera.near",
            "not a finite number",
        );
        assert!(matches!(e.kind(), SceneErrorKind::NonFinite));
        fails(
            &with_camera("[output]\nbackground = [0, inf, 0]\n"),
            5,
            "output.background[1]",
            "not a finite number",
        );
        fails(
            "[camera]\neye = [0, 0, -inf]\ntarget = [0, 0, 0]\n",
            2,
            "camera.eye[2]",
            "nan and inf are not allowed",
        );
    }

    #[test]
    fn issue15_echoed_text_is_escaped_and_cut_short() {
        assert_eq!(for_message("plain"), "plain");
        assert_eq!(
            for_message("a\u{202e}b\u{2066}c\u{200b}\u{7}"),
            "a\\u{202e}b\\u{2066}c\\u{200b}\\u{7}"
        );
        let long = for_message(&"x".repeat(5_000_000));
        assert_eq!(long.chars().count(), 60);
        assert!(long.ends_with("..."));
        assert_eq!(for_message(&"y".repeat(60)), "y".repeat(60), "60 fit whole");
    }

    #[test]
    fn position_counts_lines_and_characters() {
        let cx = Ctx::new(Path::new("a"), "ab\né=1\n\nx");
        assert_eq!(cx.position(0), (1, 1));
        assert_eq!(cx.position(3), (2, 1));
        assert_eq!(cx.position(5), (2, 2), "é is one column");
        assert_eq!(cx.position(9), (4, 1));
        assert_eq!(cx.position(100), (4, 2), "clamped to the end");
    }
}
