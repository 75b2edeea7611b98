//! What nop reads of a URDF document before deserialising it: its size and
//! nesting depth (bounded, so that hostile input cannot exhaust the stack or
//! the clock), and which tags each joint has (`<limit>`, `<mimic>`), which the
//! deserialiser fills with defaults without saying.

use std::collections::HashMap;

use quick_xml::events::{BytesStart, Event};
use quick_xml::Reader;

/// Largest URDF document nop reads, bytes (64 MiB).
pub const MAX_URDF_BYTES: usize = 64 << 20;
/// Deepest element nesting nop reads (a URDF needs 4 or 5 levels).
pub const MAX_URDF_DEPTH: usize = 128;

/// The tags present under one `<joint>`.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct JointTags {
    /// A `<limit>` element is present.
    pub limit: bool,
    /// The joint it mimics, when a `<mimic>` element is present.
    pub mimic: Option<String>,
}

/// The structural facts of a document: the tags of each top-level joint, by name.
#[derive(Clone, Debug, Default)]
pub struct Scan {
    /// Tags per joint name.
    pub joints: HashMap<String, JointTags>,
}

fn attribute(e: &BytesStart<'_>, key: &[u8]) -> Option<String> {
    e.attributes().flatten().find(|a| a.key.as_ref() == key).map(|a| String::from_utf8_lossy(&a.value).into_owned())
}

/// Check the size and depth of `text` and collect each joint's tags. A
/// document that is not well-formed XML stops the scan where it breaks: the
/// deserialiser then reports the syntax error, and nothing before the break
/// nests deeper than [`MAX_URDF_DEPTH`].
pub fn scan(text: &str) -> Result<Scan, String> {
    if text.len() > MAX_URDF_BYTES {
        return Err(format!("the description is {:.1} MB; nop reads at most {} MB", text.len() as f64 / 1e6, MAX_URDF_BYTES >> 20));
    }
    let mut reader = Reader::from_str(text);
    let mut out = Scan::default();
    let mut depth = 0usize;
    let mut joint: Option<String> = None;
    loop {
        let (element, is_empty) = match reader.read_event() {
            Ok(Event::Start(e)) => (e, false),
            Ok(Event::Empty(e)) => (e, true),
            Ok(Event::End(_)) => {
                if depth == 2 {
                    joint = None;
                }
                depth = depth.saturating_sub(1);
                continue;
            }
            Ok(Event::Eof) | Err(_) => return Ok(out),
            Ok(_) => continue,
        };
        let level = depth + 1;
        if level > MAX_URDF_DEPTH {
            return Err(format!(
                "elements nest more than {MAX_URDF_DEPTH} deep (at byte {}); a URDF needs a handful of levels",
                reader.buffer_position()
            ));
        }
        let name = element.name();
        if level == 2 && name.as_ref() == b"joint" {
            let id = attribute(&element, b"name").unwrap_or_default();
            out.joints.entry(id.clone()).or_default();
            joint = (!is_empty).then_some(id);
        } else if level == 3 {
            if let Some(id) = &joint {
                let tags = out.joints.get_mut(id).expect("entered above");
                match name.as_ref() {
                    b"limit" => tags.limit = true,
                    b"mimic" => tags.mimic = Some(attribute(&element, b"joint").unwrap_or_default()),
                    _ => {}
                }
            }
        }
        if !is_empty {
            depth = level;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joints_tags_depth_and_size() {
        let s = scan(r#"<robot name="r"><joint name="a" type="revolute"><limit effort="1"/><mimic joint="b"/></joint><joint name="b" type="fixed"/></robot>"#).unwrap();
        assert_eq!(s.joints["a"], JointTags { limit: true, mimic: Some("b".into()) });
        assert_eq!(s.joints["b"], JointTags::default());
        let deep = format!("<robot>{}{}</robot>", "<a>".repeat(200), "</a>".repeat(200));
        assert!(scan(&deep).unwrap_err().contains("nest more than 128"));
        let ok = format!("<robot>{}{}</robot>", "<a>".repeat(100), "</a>".repeat(100));
        assert!(scan(&ok).is_ok());
        assert!(scan(&" ".repeat(MAX_URDF_BYTES + 1)).unwrap_err().contains("MB"));
    }
}
