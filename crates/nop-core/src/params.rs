//! Parameter structs ([`crate::sim::SimConfig`], [`crate::rollouts::RolloutOptions`]):
//! their field tables, and the one reader and writer of their JSON, TOML and
//! YAML forms that Rust and Python share.
//!
//! Every field is declared once, in a `…_fields!` macro next to its struct,
//! with its doc, type, default and unit; the struct, its `Default`, its
//! [`Field`] table and the Python properties are all generated from that list.

use std::path::Path;

use serde::de::DeserializeOwned;
use serde::Serialize;
use serde_json::{Map, Value};

use crate::error::{NopError, Result};

/// One documented field of a parameter struct.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Field {
    /// The field's name, as in files and in Python.
    pub name: &'static str,
    /// Its unit ("-" for none).
    pub unit: &'static str,
    /// Its meaning (the field's doc comment).
    pub doc: &'static str,
    /// Its Rust type, as written in the declaration.
    pub kind: &'static str,
}

impl Field {
    /// What a valid value looks like, for error messages.
    pub fn expected(&self) -> String {
        let kind: String = self.kind.chars().filter(|c| !c.is_whitespace()).collect();
        match kind.as_str() {
            "f64" => "a finite number".into(),
            "bool" => "true or false".into(),
            "usize" | "u64" => "a whole number ≥ 0".into(),
            "Vec<f64>" => "a list of finite numbers".into(),
            "[f64;2]" => "a pair of finite numbers [min, max]".into(),
            "Sampling" => "a sampling schedule, e.g. {kind = \"uniform\", h = 0.05}".into(),
            "DelayVariation" => "a delay profile, e.g. {kind = \"sinusoid\", amplitude = 0.05, frequency = 1.0}".into(),
            other => format!("a value of type {other}"),
        }
    }
}

/// A parameter struct with a field table: parsed field by field, so that an
/// error names the field, its value and what was expected.
pub trait Params: Serialize + DeserializeOwned + Default + Clone {
    /// The fields, in declaration order.
    const FIELDS: &'static [Field];
    /// What the struct is called in messages and file headers.
    const WHAT: &'static str;

    /// The fields and values as a JSON object.
    fn to_map(&self) -> Map<String, Value> {
        match serde_json::to_value(self) {
            Ok(Value::Object(map)) => map,
            _ => unreachable!("parameter structs serialise to JSON objects"),
        }
    }

    /// Defaults overridden by `values`; unknown names and ill-typed values are
    /// `NopError::Config` naming the field. Values are not range-checked here
    /// (that is each struct's `validate`).
    fn from_map(values: &Map<String, Value>) -> Result<Self> {
        Self::default().with_changes(values)
    }

    /// A copy with the fields in `changes` replaced (checked as in [`Params::from_map`]).
    fn with_changes(&self, changes: &Map<String, Value>) -> Result<Self> {
        let mut map = self.to_map();
        for (name, value) in changes {
            let field = Self::FIELDS.iter().find(|f| f.name == name).ok_or_else(|| {
                let names: Vec<&str> = Self::FIELDS.iter().map(|f| f.name).collect();
                NopError::config(name, value, format!("a known field of the {} ({})", Self::WHAT, names.join(", ")))
            })?;
            // Try this one field on its own, so that the error names it.
            let mut single = self.to_map();
            single.insert(name.clone(), value.clone());
            serde_json::from_value::<Self>(Value::Object(single)).map_err(|_| NopError::config(name, value, field.expected()))?;
            map.insert(name.clone(), value.clone());
        }
        serde_json::from_value(Value::Object(map)).map_err(|e| NopError::config(Self::WHAT, "(the fields together)", e.to_string()))
    }

    /// Parse a JSON object (the exchange format of artefacts).
    fn from_json(text: &str) -> Result<Self> {
        match serde_json::from_str::<Value>(text) {
            Ok(Value::Object(map)) => Self::from_map(&map),
            Ok(other) => Err(NopError::config(Self::WHAT, short(&other.to_string()), "a JSON object of fields")),
            Err(e) => Err(NopError::config(Self::WHAT, short(text), format!("valid JSON ({e})"))),
        }
    }

    /// Serialise to compact JSON (recorded in every artefact).
    fn to_json(&self) -> String {
        Value::Object(self.to_map()).to_string()
    }

    /// Parse TOML text; `source` names it in errors.
    fn from_toml(text: &str, source: &str) -> Result<Self> {
        let table: toml::Table =
            text.parse().map_err(|e: toml::de::Error| NopError::config(Self::WHAT, source, format!("valid TOML: {}", e.message())))?;
        let mut map = Map::new();
        for (name, value) in table {
            let json = toml_to_json(&value)
                .ok_or_else(|| NopError::config(&name, &value, "finite numbers (TOML's nan and inf are not parameters)"))?;
            map.insert(name, json);
        }
        Self::from_map(&map)
    }

    /// TOML with one commented line per field: `name = value  # unit: meaning`.
    fn to_toml(&self) -> String {
        let map = self.to_map();
        let mut out = format!("# nop {} (nop {})\n", Self::WHAT, crate::VERSION);
        for f in Self::FIELDS {
            let value = toml::Value::try_from(&map[f.name]).map(|v| v.to_string()).unwrap_or_else(|_| map[f.name].to_string());
            out.push_str(&format!("{} = {}  # {}: {}\n", f.name, value, f.unit, f.doc.trim()));
        }
        out
    }

    /// Parse YAML text (a mapping of fields); `source` names it in errors.
    fn from_yaml(text: &str, source: &str) -> Result<Self> {
        let value: serde_norway::Value =
            serde_norway::from_str(text).map_err(|e| NopError::config(Self::WHAT, source, format!("valid YAML: {e}")))?;
        let mapping = match value {
            serde_norway::Value::Mapping(m) => m,
            serde_norway::Value::Null => Default::default(),
            _ => return Err(NopError::config(Self::WHAT, source, "a YAML mapping of fields")),
        };
        let mut map = Map::new();
        for (key, value) in mapping {
            let name =
                key.as_str().ok_or_else(|| NopError::config(Self::WHAT, format!("{key:?}"), "field names that are strings"))?.to_string();
            let json = yaml_to_json(&value)
                .ok_or_else(|| NopError::config(&name, format!("{value:?}"), "finite numbers (YAML's .nan and .inf are not parameters)"))?;
            map.insert(name, json);
        }
        Self::from_map(&map)
    }

    /// YAML, fields in declaration order.
    fn to_yaml(&self) -> String {
        let map = self.to_map();
        let mut out = format!("# nop {} (nop {})\n", Self::WHAT, crate::VERSION);
        for f in Self::FIELDS {
            let value = serde_norway::to_string(&map[f.name]).unwrap_or_default();
            let value = value.trim_end();
            // A mapping goes in a block even when it has one key ("kind: constant").
            let block = value.contains('\n') || map[f.name].is_object();
            let inline = if block { format!("\n  {}", value.replace('\n', "\n  ")) } else { format!(" {value}") };
            out.push_str(&format!("# {}: {}\n{}:{}\n", f.unit, f.doc.trim(), f.name, inline));
        }
        out
    }

    /// Read a `.toml`, `.yaml` or `.yml` file (by extension; TOML otherwise).
    fn load(path: &Path) -> Result<Self> {
        let shown = path.display().to_string();
        let bytes = std::fs::read(path).map_err(|e| NopError::io(&shown, format!("cannot read the {}: {e}", Self::WHAT)))?;
        let text = String::from_utf8(bytes).map_err(|_| NopError::config(Self::WHAT, &shown, "a UTF-8 text file (TOML or YAML)"))?;
        if is_yaml(path) {
            Self::from_yaml(&text, &shown)
        } else {
            Self::from_toml(&text, &shown)
        }
    }

    /// Write TOML (or YAML for `.yaml`/`.yml`) atomically.
    fn save(&self, path: &Path) -> Result<()> {
        let text = if is_yaml(path) { self.to_yaml() } else { self.to_toml() };
        crate::io::write_atomic(path, text.as_bytes())
    }

    /// A table of every field: name, default, unit, meaning.
    fn describe() -> String {
        let defaults = Self::default().to_map();
        Self::FIELDS
            .iter()
            .map(|f| format!("{:24} {:>12}  [{}]  {}", f.name, defaults[f.name].to_string(), f.unit, f.doc.trim()))
            .collect::<Vec<_>>()
            .join("\n")
    }
}

fn is_yaml(path: &Path) -> bool {
    matches!(path.extension().and_then(|e| e.to_str()), Some("yaml" | "yml"))
}

fn short(text: &str) -> String {
    text.chars().take(80).collect()
}

/// TOML to JSON; `None` when a float is not finite.
fn toml_to_json(v: &toml::Value) -> Option<Value> {
    Some(match v {
        toml::Value::String(s) => Value::String(s.clone()),
        toml::Value::Integer(i) => Value::from(*i),
        toml::Value::Float(x) => Value::Number(serde_json::Number::from_f64(*x)?),
        toml::Value::Boolean(b) => Value::Bool(*b),
        toml::Value::Datetime(d) => Value::String(d.to_string()),
        toml::Value::Array(a) => Value::Array(a.iter().map(toml_to_json).collect::<Option<_>>()?),
        toml::Value::Table(t) => Value::Object(t.iter().map(|(k, v)| Some((k.clone(), toml_to_json(v)?))).collect::<Option<_>>()?),
    })
}

/// YAML to JSON; `None` when a float is not finite or a key is not a string.
fn yaml_to_json(v: &serde_norway::Value) -> Option<Value> {
    use serde_norway::Value as Y;
    Some(match v {
        Y::Null => Value::Null,
        Y::Bool(b) => Value::Bool(*b),
        Y::Number(n) => {
            if let Some(i) = n.as_i64() {
                Value::from(i)
            } else if let Some(u) = n.as_u64() {
                Value::from(u)
            } else {
                Value::Number(serde_json::Number::from_f64(n.as_f64()?)?)
            }
        }
        Y::String(s) => Value::String(s.clone()),
        Y::Sequence(s) => Value::Array(s.iter().map(yaml_to_json).collect::<Option<_>>()?),
        Y::Mapping(m) => Value::Object(m.iter().map(|(k, v)| Some((k.as_str()?.to_string(), yaml_to_json(v)?))).collect::<Option<_>>()?),
        Y::Tagged(t) => yaml_to_json(&t.value)?,
    })
}
