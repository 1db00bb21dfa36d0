//! Strict loading: parse, deserialise, validate, and point every error at its file, line,
//! column and key.
//!
//! serde stops at the first error it meets and the validator at none, so loading runs both and
//! reports what it can. Locations come from one spanned parse of the document
//! ([`toml::de::DeTable`]): a serde error has a byte span that is mapped to the key it falls in,
//! and a validation issue has a key path that is mapped back to a span.

use std::fmt;
use std::ops::Range;
use std::path::{Path, PathBuf};

use toml::de::{DeTable, DeValue};

use crate::Scenario;
use crate::validate::{self, Issue};

/// One segment of a key path: `world.rooms[1].size` is `[Key(world), Key(rooms), Index(1), Key(size)]`.
#[derive(Debug, Clone, PartialEq, Eq)]
pub enum Seg {
    Key(String),
    Index(usize),
}

/// A dotted key path, printed as `world.rooms[1].size`.
#[derive(Debug, Clone, PartialEq, Eq, Default)]
pub struct KeyPath(pub Vec<Seg>);

impl KeyPath {
    pub fn key(mut self, k: &str) -> Self {
        self.0.push(Seg::Key(k.to_owned()));
        self
    }
    pub fn index(mut self, i: usize) -> Self {
        self.0.push(Seg::Index(i));
        self
    }
}

impl fmt::Display for KeyPath {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        for (i, s) in self.0.iter().enumerate() {
            match s {
                Seg::Key(k) if i == 0 => write!(f, "{k}")?,
                Seg::Key(k) => write!(f, ".{k}")?,
                Seg::Index(n) => write!(f, "[{n}]")?,
            }
        }
        Ok(())
    }
}

/// One problem in one scene file, with where it is.
#[derive(Debug, Clone, PartialEq)]
pub struct SceneError {
    pub file: PathBuf,
    /// 1-based; 0 when the problem is not in the text (the file cannot be read).
    pub line: usize,
    pub column: usize,
    /// The key the problem is at (empty for syntax errors outside any key).
    pub key: String,
    pub message: String,
}

impl fmt::Display for SceneError {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        write!(f, "{}", self.file.display())?;
        if self.line > 0 {
            write!(f, ":{}:{}", self.line, self.column)?;
        }
        if !self.key.is_empty() {
            write!(f, ": `{}`", self.key)?;
        }
        write!(f, ": {}", self.message)
    }
}

/// Every problem found in a scene file (at least one).
#[derive(Debug, Clone, PartialEq)]
pub struct SceneErrors(pub Vec<SceneError>);

impl fmt::Display for SceneErrors {
    fn fmt(&self, f: &mut fmt::Formatter) -> fmt::Result {
        for (i, e) in self.0.iter().enumerate() {
            if i > 0 {
                writeln!(f)?;
            }
            write!(f, "{e}")?;
        }
        Ok(())
    }
}

impl std::error::Error for SceneErrors {}

/// Read and load a scene file.
pub fn load_file(path: &Path) -> Result<Scenario, SceneErrors> {
    let text = std::fs::read_to_string(path).map_err(|e| {
        SceneErrors(vec![SceneError {
            file: path.to_owned(),
            line: 0,
            column: 0,
            key: String::new(),
            message: format!("cannot read scene file: {e}"),
        }])
    })?;
    let mut s = load_str(&text, path)?;
    s.source = Some(path.to_owned());
    Ok(s)
}

/// Load a scene from its text; `path` names it in errors and anchors relative asset paths.
pub fn load_str(text: &str, path: &Path) -> Result<Scenario, SceneErrors> {
    let doc = DeTable::parse(text);
    let err = |span: Option<Range<usize>>, key: String, message: String| SceneError {
        file: path.to_owned(),
        line: span.as_ref().map_or(0, |s| line_col(text, s.start).0),
        column: span.as_ref().map_or(0, |s| line_col(text, s.start).1),
        key,
        message,
    };
    let doc = match doc {
        Ok(d) => d,
        Err(e) => {
            return Err(SceneErrors(vec![err(
                e.span(),
                String::new(),
                tidy(e.message()),
            )]));
        }
    };
    let scenario: Scenario = match toml::from_str(text) {
        Ok(s) => s,
        Err(e) => {
            let mut span = e.span();
            let mut key = span
                .as_ref()
                .map(|s| key_at(doc.get_ref(), s.clone()))
                .unwrap_or_default();
            // Inside a tagged table serde sees the table, not the key: name the key itself
            // (a misspelt key, or the key whose value is not one of its choices).
            let inner = unknown_field(e.message())
                .filter(|field| key.0.last() != Some(&Seg::Key((*field).to_owned())))
                .map(str::to_owned)
                .or_else(|| {
                    let variant = unknown_variant(e.message())?;
                    table_at(doc.get_ref(), &key.0)?
                        .iter()
                        .find(|(_, v)| v.get_ref().as_str() == Some(variant))
                        .map(|(k, _)| k.get_ref().to_string())
                });
            if let Some(field) = inner {
                let deeper = key.clone().key(&field);
                let s = span_of(doc.get_ref(), &deeper.0);
                if s != (0..0) {
                    span = Some(s);
                    key = deeper;
                }
            }
            return Err(SceneErrors(vec![err(
                span,
                key.to_string(),
                tidy(e.message()),
            )]));
        }
    };
    let base = path.parent().unwrap_or(Path::new("."));
    let issues = validate::validate(&scenario, base);
    if issues.is_empty() {
        return Ok(scenario);
    }
    Err(SceneErrors(
        issues
            .into_iter()
            .map(|Issue { path: key, message }| {
                let span = span_of(doc.get_ref(), &key.0);
                err(Some(span), key.to_string(), message)
            })
            .collect(),
    ))
}

/// `X` of serde's "unknown field `X`, expected ...".
fn unknown_field(message: &str) -> Option<&str> {
    message.strip_prefix("unknown field `")?.split('`').next()
}

/// `X` of serde's "unknown variant `X`, expected ...".
fn unknown_variant(message: &str) -> Option<&str> {
    message.strip_prefix("unknown variant `")?.split('`').next()
}

/// The table at `path` (through arrays of tables), if that is a table.
fn table_at<'t, 'a>(table: &'t DeTable<'a>, path: &[Seg]) -> Option<&'t DeTable<'a>> {
    let mut tab = Some(table);
    let mut found = 0;
    for (_, v) in along(table, path) {
        tab = v.as_table();
        found += 1;
    }
    (found == path.len()).then_some(tab).flatten()
}

/// Each step of `path` that exists, in order: the span that names it (a table's header, a
/// value's text, an array element) and the value there. Stops at the first missing step.
fn along<'t, 'a, 'p>(
    table: &'t DeTable<'a>,
    path: &'p [Seg],
) -> impl Iterator<Item = (Range<usize>, &'t DeValue<'a>)> + use<'t, 'a, 'p> {
    let mut tab = Some(table);
    let mut cur: Option<&DeValue> = None;
    path.iter().map_while(move |seg| {
        let (span, v) = match (seg, tab, cur) {
            (Seg::Key(k), Some(t), _) => t
                .iter()
                .find(|(key, _)| key.get_ref().as_ref() == k.as_str())
                .map(|(key, v)| {
                    // A table's own span is its header; a value's span is the value.
                    let span = if v.get_ref().is_table() {
                        key.span()
                    } else {
                        v.span()
                    };
                    (span, v)
                })?,
            (Seg::Index(i), _, Some(DeValue::Array(a))) => a.get(*i).map(|v| (v.span(), v))?,
            _ => return None,
        };
        cur = Some(v.get_ref());
        tab = v.get_ref().as_table();
        Some((span, v.get_ref()))
    })
}

fn tidy(m: &str) -> String {
    m.trim().replace('\n', " ")
}

/// 1-based line and column (in characters) of a byte offset.
fn line_col(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let col = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, col)
}

/// The deepest key whose key or value contains `span`. Tables are not contiguous in the
/// text (a `[table]` header's span is the header alone), so every node is visited.
fn key_at(table: &DeTable, span: Range<usize>) -> KeyPath {
    fn contains(r: &Range<usize>, span: &Range<usize>) -> bool {
        r.start <= span.start && span.start < r.end.max(r.start + 1)
    }
    fn walk(v: &DeValue, span: &Range<usize>, path: &mut KeyPath, best: &mut KeyPath) {
        let mut visit = |seg: Seg, spans: &[Range<usize>], child: &DeValue| {
            path.0.push(seg);
            if spans.iter().any(|r| contains(r, span)) && path.0.len() > best.0.len() {
                *best = path.clone();
            }
            walk(child, span, path, best);
            path.0.pop();
        };
        match v {
            DeValue::Table(t) => {
                for (k, v) in t.iter() {
                    visit(
                        Seg::Key(k.get_ref().to_string()),
                        &[k.span(), v.span()],
                        v.get_ref(),
                    );
                }
            }
            DeValue::Array(a) => {
                for (i, v) in a.iter().enumerate() {
                    visit(Seg::Index(i), &[v.span()], v.get_ref());
                }
            }
            _ => {}
        }
    }
    let (mut path, mut best) = (KeyPath::default(), KeyPath::default());
    for (k, v) in table.iter() {
        path.0.push(Seg::Key(k.get_ref().to_string()));
        if [k.span(), v.span()].iter().any(|r| contains(r, &span)) && path.0.len() > best.0.len() {
            best = path.clone();
        }
        walk(v.get_ref(), &span, &mut path, &mut best);
        path.0.pop();
    }
    best
}

/// The span of the value at `path`, or of the deepest part of it that exists (a missing key
/// points at the table that lacks it).
fn span_of(table: &DeTable, path: &[Seg]) -> Range<usize> {
    along(table, path).last().map_or(0..0, |(span, _)| span)
}
