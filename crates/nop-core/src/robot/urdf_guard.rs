//! What nop reads of a URDF document before deserialising it: its size and
//! nesting depth (bounded, so that hostile input cannot exhaust the stack or
//! the clock), which tags each joint has (`<limit>`, `<mimic>`), which the
//! deserialiser fills with defaults without saying, and where the appearance
//! elements are (`<visual>` and `<collision>` of a link, top-level
//! `<material>`): they never affect the dynamics, so nop removes them before
//! deserialising and a malformed one cannot stop a description from loading.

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

/// One appearance element of the document: a link's `<visual>` or
/// `<collision>`, or a top-level `<material>`.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Appearance {
    /// `visual`, `collision` or `material`.
    pub tag: &'static str,
    /// The link it belongs to (visual, collision) or the material's name.
    pub owner: String,
    /// Its bytes in the document, start tag to end tag.
    pub range: std::ops::Range<usize>,
}

/// The structural facts of a document: the tags of each top-level joint, by
/// name, and the appearance elements, in document order.
#[derive(Clone, Debug, Default)]
pub struct Scan {
    /// Tags per joint name.
    pub joints: HashMap<String, JointTags>,
    /// Complete appearance elements (an unclosed one is left in place for the
    /// deserialiser to report).
    pub appearance: Vec<Appearance>,
}

impl Scan {
    /// `text` without its appearance elements.
    pub fn without_appearance(&self, text: &str) -> String {
        let mut out = String::with_capacity(text.len());
        let mut at = 0;
        for a in &self.appearance {
            out.push_str(&text[at..a.range.start]);
            at = a.range.end;
        }
        out.push_str(&text[at..]);
        out
    }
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
    let mut link: Option<String> = None;
    // The appearance element being read: its tag, owner, start byte and level.
    let mut open: Option<(&'static str, String, usize, usize)> = None;
    loop {
        let (element, is_empty) = match reader.read_event() {
            Ok(Event::Start(e)) => (e, false),
            Ok(Event::Empty(e)) => (e, true),
            Ok(Event::End(_)) => {
                if depth == 2 {
                    joint = None;
                    link = None;
                }
                if open.as_ref().is_some_and(|o| o.3 == depth) {
                    let (tag, owner, start, _) = open.take().expect("checked");
                    out.appearance.push(Appearance { tag, owner, range: start..reader.buffer_position() as usize });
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
        if open.is_none() {
            let tag = match (level, name.as_ref(), &link) {
                (2, b"material", _) => Some(("material", attribute(&element, b"name").unwrap_or_default())),
                (3, b"visual", Some(l)) => Some(("visual", l.clone())),
                (3, b"collision", Some(l)) => Some(("collision", l.clone())),
                _ => None,
            };
            if let Some((tag, owner)) = tag {
                // The start tag holds no '<' but its first: the last one before its end is where it starts.
                let end = reader.buffer_position() as usize;
                let start = text[..end].rfind('<').unwrap_or(end);
                if is_empty {
                    out.appearance.push(Appearance { tag, owner, range: start..end });
                } else {
                    open = Some((tag, owner, start, level));
                }
            }
        }
        if level == 2 && name.as_ref() == b"link" && !is_empty {
            link = Some(attribute(&element, b"name").unwrap_or_default());
        }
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

    #[test]
    fn appearance_elements_are_found_and_removed() {
        let text = r#"<robot name="r"><material name="m"><texture/></material><link name="a"><inertial/><visual><geometry><box size="1 1 1"/></geometry></visual><collision/></link><link name="b"/></robot>"#;
        let s = scan(text).unwrap();
        let found: Vec<(&str, &str)> = s.appearance.iter().map(|a| (a.tag, a.owner.as_str())).collect();
        assert_eq!(found, [("material", "m"), ("visual", "a"), ("collision", "a")]);
        assert_eq!(s.without_appearance(text), r#"<robot name="r"><link name="a"><inertial/></link><link name="b"/></robot>"#);
        // An unclosed visual stays, for the deserialiser to report.
        let broken = r#"<robot name="r"><link name="a"><visual><geometry>"#;
        assert_eq!(scan(broken).unwrap().without_appearance(broken), broken);
    }
}
