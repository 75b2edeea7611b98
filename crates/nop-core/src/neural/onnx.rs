//! A reader of the ONNX file format: the parts of `ModelProto` that the native
//! evaluator ([`crate::neural::native`]) needs, read straight from the
//! protobuf wire format (no generated code, no dependency).
//!
//! Read: the model's IR version and operator sets; the graph's nodes (op,
//! domain, inputs, outputs, attributes), initializers (float32 and int64
//! tensors, raw or in their typed fields), inputs and outputs with their
//! shapes. Everything else in the file (doc strings, metadata, value infos) is
//! skipped. A file that is not well-formed protobuf, or that uses what the
//! evaluator cannot honour (external data, sparse initializers, a tensor type
//! other than float32 or int64, a field of the wrong wire type), is a
//! [`NopError::Model`] naming the file and the field.

use std::path::Path;

use crate::error::{NopError, Result};

/// ONNX `TensorProto.DataType` FLOAT.
pub const FLOAT: i32 = 1;
/// ONNX `TensorProto.DataType` INT64.
pub const INT64: i32 = 7;

/// The values of an initializer or of a tensor attribute.
#[derive(Clone, Debug, PartialEq)]
pub enum TensorData {
    /// float32 values, row-major.
    F32(Vec<f32>),
    /// int64 values (shapes, axes).
    I64(Vec<i64>),
}

/// A constant tensor of the file.
#[derive(Clone, Debug, PartialEq)]
pub struct Tensor {
    /// Its name (an initializer's is the value it defines).
    pub name: String,
    /// Its dimensions.
    pub dims: Vec<usize>,
    /// Its values (as many as the dimensions' product).
    pub data: TensorData,
}

/// An attribute's value.
#[derive(Clone, Debug, PartialEq)]
pub enum Attribute {
    /// `f`.
    Float(f32),
    /// `i`.
    Int(i64),
    /// `s` (bytes, shown as UTF-8).
    String(String),
    /// `ints`.
    Ints(Vec<i64>),
    /// `floats`.
    Floats(Vec<f32>),
    /// `t`.
    Tensor(Tensor),
    /// A kind the evaluator never reads (graphs, strings, ...): its field number.
    Other(u32),
}

/// One node of the graph.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Node {
    /// `op_type`.
    pub op: String,
    /// `domain` ("" for the default ONNX domain).
    pub domain: String,
    /// `name` (may be empty).
    pub name: String,
    /// Input value names ("" for an omitted optional input).
    pub inputs: Vec<String>,
    /// Output value names.
    pub outputs: Vec<String>,
    /// Attributes by name, in file order.
    pub attributes: Vec<(String, Attribute)>,
}

impl Node {
    /// The attribute `name`, if present.
    pub fn attribute(&self, name: &str) -> Option<&Attribute> {
        self.attributes.iter().find(|(n, _)| n == name).map(|(_, a)| a)
    }

    /// How the node is named in errors: `Op 'name'` (or its first output when unnamed).
    pub fn label(&self) -> String {
        let name = if self.name.is_empty() { self.outputs.first().map(String::as_str).unwrap_or("") } else { &self.name };
        format!("{} '{}'", self.op, name)
    }
}

/// A dimension of a graph input's or output's declared shape.
#[derive(Clone, Debug, PartialEq)]
pub enum Dim {
    /// A fixed size.
    Fixed(usize),
    /// A named (symbolic) size, e.g. "batch", or an unnamed unknown one.
    Symbolic(String),
}

/// A graph input or output: its name, element type and declared shape.
#[derive(Clone, Debug, PartialEq)]
pub struct ValueInfo {
    /// The value's name.
    pub name: String,
    /// Its element type (`TensorProto.DataType`; 0 when not a tensor).
    pub elem_type: i32,
    /// Its shape (`None` when the file declares none).
    pub shape: Option<Vec<Dim>>,
}

/// The parts of an ONNX model the native evaluator reads.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Model {
    /// `ir_version`.
    pub ir_version: i64,
    /// Operator sets: (domain, version).
    pub opsets: Vec<(String, i64)>,
    /// The graph's nodes, in file (topological) order.
    pub nodes: Vec<Node>,
    /// The graph's initializers.
    pub initializers: Vec<Tensor>,
    /// The graph's inputs.
    pub inputs: Vec<ValueInfo>,
    /// The graph's outputs.
    pub outputs: Vec<ValueInfo>,
}

impl Model {
    /// Read the ONNX file at `path`.
    pub fn load(path: &Path) -> Result<Model> {
        let bytes = std::fs::read(path).map_err(|e| NopError::io(path, format!("cannot read the ONNX model: {e}")))?;
        Model::parse(&bytes, path)
    }

    /// Parse the bytes of an ONNX file (`path` names it in errors).
    pub fn parse(bytes: &[u8], path: &Path) -> Result<Model> {
        let fail = |what: String| NopError::model(path, format!("not a readable ONNX file: {what}"));
        let mut model = Model::default();
        let mut graph = None;
        let mut r = Reader::new(bytes, "ModelProto");
        while let Some((field, value)) = r.next().map_err(fail)? {
            match (field, value) {
                (1, Wire::Varint(v)) => model.ir_version = v as i64,
                (7, Wire::Bytes(b)) => graph = Some(b),
                (8, Wire::Bytes(b)) => model.opsets.push(opset(b).map_err(fail)?),
                (1 | 7 | 8, _) => return Err(fail(format!("ModelProto field {field} has the wrong wire type"))),
                _ => {}
            }
        }
        let graph = graph.ok_or_else(|| fail("the model has no graph".into()))?;
        let mut r = Reader::new(graph, "GraphProto");
        while let Some((field, value)) = r.next().map_err(fail)? {
            match (field, value) {
                (1, Wire::Bytes(b)) => model.nodes.push(node(b).map_err(fail)?),
                (5, Wire::Bytes(b)) => model.initializers.push(tensor(b, path)?),
                (11, Wire::Bytes(b)) => model.inputs.push(value_info(b).map_err(fail)?),
                (12, Wire::Bytes(b)) => model.outputs.push(value_info(b).map_err(fail)?),
                (15, _) => {
                    return Err(NopError::model(path, "the graph has sparse initializers, which the native path does not read"));
                }
                (1 | 5 | 11 | 12, _) => return Err(fail(format!("GraphProto field {field} has the wrong wire type"))),
                _ => {}
            }
        }
        Ok(model)
    }
}

/// A field's value as the wire format carries it.
#[derive(Clone, Copy, Debug)]
enum Wire<'a> {
    Varint(u64),
    Fixed64,
    Bytes(&'a [u8]),
    Fixed32(u32),
}

/// Reads (field number, value) pairs of one message.
struct Reader<'a> {
    bytes: &'a [u8],
    at: usize,
    message: &'static str,
}

impl<'a> Reader<'a> {
    fn new(bytes: &'a [u8], message: &'static str) -> Self {
        Reader { bytes, at: 0, message }
    }

    fn varint(&mut self) -> std::result::Result<u64, String> {
        let mut value = 0u64;
        for shift in (0..64).step_by(7) {
            let byte = *self.bytes.get(self.at).ok_or_else(|| format!("{} ends inside a varint", self.message))?;
            self.at += 1;
            value |= u64::from(byte & 0x7f) << shift;
            if byte & 0x80 == 0 {
                return Ok(value);
            }
        }
        Err(format!("{} has a varint longer than 10 bytes", self.message))
    }

    fn take(&mut self, n: usize) -> std::result::Result<&'a [u8], String> {
        let end = self.at.checked_add(n).filter(|&e| e <= self.bytes.len()).ok_or_else(|| {
            format!("{} declares {n} bytes at offset {} but has {} left", self.message, self.at, self.bytes.len() - self.at)
        })?;
        let out = &self.bytes[self.at..end];
        self.at = end;
        Ok(out)
    }

    fn next(&mut self) -> std::result::Result<Option<(u32, Wire<'a>)>, String> {
        if self.at >= self.bytes.len() {
            return Ok(None);
        }
        let key = self.varint()?;
        let field = u32::try_from(key >> 3).map_err(|_| format!("{} has a field number beyond 2^32", self.message))?;
        let value = match key & 7 {
            0 => Wire::Varint(self.varint()?),
            1 => {
                self.take(8)?;
                Wire::Fixed64
            }
            2 => {
                let n = usize::try_from(self.varint()?).map_err(|_| format!("{} has a length beyond the address space", self.message))?;
                Wire::Bytes(self.take(n)?)
            }
            5 => Wire::Fixed32(u32::from_le_bytes(self.take(4)?.try_into().unwrap_or([0; 4]))),
            other => return Err(format!("{} field {field} has wire type {other} (groups are not used by ONNX)", self.message)),
        };
        Ok(Some((field, value)))
    }
}

fn utf8(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

/// Repeated int64 values: packed (one length-delimited field) or one varint per field.
fn push_varints(out: &mut Vec<i64>, value: Wire<'_>, what: &'static str) -> std::result::Result<(), String> {
    match value {
        Wire::Varint(v) => out.push(v as i64),
        Wire::Bytes(b) => {
            let mut r = Reader::new(b, what);
            while r.at < b.len() {
                out.push(r.varint()? as i64);
            }
        }
        _ => return Err(format!("{what} has the wrong wire type")),
    }
    Ok(())
}

/// Repeated float values: packed or one fixed32 per field.
fn push_floats(out: &mut Vec<f32>, value: Wire<'_>, what: &'static str) -> std::result::Result<(), String> {
    match value {
        Wire::Fixed32(v) => out.push(f32::from_bits(v)),
        Wire::Bytes(b) if b.len() % 4 == 0 => {
            out.extend(b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])));
        }
        _ => return Err(format!("{what} has the wrong wire type or length")),
    }
    Ok(())
}

fn opset(b: &[u8]) -> std::result::Result<(String, i64), String> {
    let (mut domain, mut version) = (String::new(), 0);
    let mut r = Reader::new(b, "OperatorSetIdProto");
    while let Some((field, value)) = r.next()? {
        match (field, value) {
            (1, Wire::Bytes(s)) => domain = utf8(s),
            (2, Wire::Varint(v)) => version = v as i64,
            _ => {}
        }
    }
    Ok((domain, version))
}

fn node(b: &[u8]) -> std::result::Result<Node, String> {
    let mut n = Node::default();
    let mut r = Reader::new(b, "NodeProto");
    while let Some((field, value)) = r.next()? {
        match (field, value) {
            (1, Wire::Bytes(s)) => n.inputs.push(utf8(s)),
            (2, Wire::Bytes(s)) => n.outputs.push(utf8(s)),
            (3, Wire::Bytes(s)) => n.name = utf8(s),
            (4, Wire::Bytes(s)) => n.op = utf8(s),
            (5, Wire::Bytes(s)) => n.attributes.push(attribute(s)?),
            (7, Wire::Bytes(s)) => n.domain = utf8(s),
            (1..=5 | 7, _) => return Err(format!("NodeProto field {field} has the wrong wire type")),
            _ => {}
        }
    }
    Ok(n)
}

fn attribute(b: &[u8]) -> std::result::Result<(String, Attribute), String> {
    let mut name = String::new();
    let mut value: Option<Attribute> = None;
    let (mut ints, mut floats) = (Vec::new(), Vec::new());
    let mut r = Reader::new(b, "AttributeProto");
    while let Some((field, v)) = r.next()? {
        match (field, v) {
            (1, Wire::Bytes(s)) => name = utf8(s),
            (2, Wire::Fixed32(x)) => value = Some(Attribute::Float(f32::from_bits(x))),
            (3, Wire::Varint(x)) => value = Some(Attribute::Int(x as i64)),
            (4, Wire::Bytes(s)) => value = Some(Attribute::String(utf8(s))),
            (5, Wire::Bytes(s)) => {
                value = Some(Attribute::Tensor(tensor(s, Path::new("attribute")).map_err(|e| e.to_string())?));
            }
            (7, v) => push_floats(&mut floats, v, "AttributeProto.floats")?,
            (8, v) => push_varints(&mut ints, v, "AttributeProto.ints")?,
            (6 | 9 | 10 | 11 | 22 | 23, _) => value = Some(Attribute::Other(field)),
            _ => {}
        }
    }
    let value = match value {
        Some(v) => v,
        None if !floats.is_empty() => Attribute::Floats(floats),
        // An empty list is an `ints` list here (the evaluator reads no empty `floats`).
        None => Attribute::Ints(ints),
    };
    Ok((name, value))
}

fn tensor(b: &[u8], path: &Path) -> Result<Tensor> {
    let fail = |what: String| NopError::model(path, format!("not a readable ONNX file: {what}"));
    let mut name = String::new();
    let mut dims = Vec::new();
    let mut data_type = 0;
    let mut raw: Option<&[u8]> = None;
    let (mut floats, mut int64s) = (Vec::new(), Vec::new());
    let mut external = false;
    let mut r = Reader::new(b, "TensorProto");
    while let Some((field, v)) = r.next().map_err(fail)? {
        match (field, v) {
            (1, v) => push_varints(&mut dims, v, "TensorProto.dims").map_err(fail)?,
            (2, Wire::Varint(x)) => data_type = x as i32,
            (4, v) => push_floats(&mut floats, v, "TensorProto.float_data").map_err(fail)?,
            (7, v) => push_varints(&mut int64s, v, "TensorProto.int64_data").map_err(fail)?,
            (8, Wire::Bytes(s)) => name = utf8(s),
            (9, Wire::Bytes(s)) => raw = Some(s),
            (13, _) => external = true,
            (14, Wire::Varint(1)) => external = true,
            _ => {}
        }
    }
    if external {
        return Err(NopError::model(
            path,
            format!("tensor '{name}' keeps its data in an external file, which the native path does not read"),
        ));
    }
    let dims: Vec<usize> = dims
        .iter()
        .map(|&d| usize::try_from(d).map_err(|_| NopError::model(path, format!("tensor '{name}' has a negative dimension {d}"))))
        .collect::<Result<_>>()?;
    let count = dims
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or_else(|| NopError::model(path, format!("tensor '{name}' has dimensions {dims:?} whose product overflows")))?;
    let data = match data_type {
        FLOAT => {
            if let Some(raw) = raw {
                if raw.len() != count * 4 {
                    return Err(NopError::model(
                        path,
                        format!("tensor '{name}' has {} raw bytes, its dimensions {dims:?} need {}", raw.len(), count * 4),
                    ));
                }
                floats = raw.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect();
            }
            TensorData::F32(floats)
        }
        INT64 => {
            if let Some(raw) = raw {
                if raw.len() != count * 8 {
                    return Err(NopError::model(
                        path,
                        format!("tensor '{name}' has {} raw bytes, its dimensions {dims:?} need {}", raw.len(), count * 8),
                    ));
                }
                int64s = raw.chunks_exact(8).map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]])).collect();
            }
            TensorData::I64(int64s)
        }
        other => {
            return Err(NopError::model(
                path,
                format!("tensor '{name}' has element type {other}; the native path reads float32 ({FLOAT}) and int64 ({INT64}) tensors"),
            ))
        }
    };
    let len = match &data {
        TensorData::F32(v) => v.len(),
        TensorData::I64(v) => v.len(),
    };
    if len != count {
        return Err(NopError::model(path, format!("tensor '{name}' has {len} values, its dimensions {dims:?} need {count}")));
    }
    Ok(Tensor { name, dims, data })
}

fn value_info(b: &[u8]) -> std::result::Result<ValueInfo, String> {
    let mut info = ValueInfo { name: String::new(), elem_type: 0, shape: None };
    let mut r = Reader::new(b, "ValueInfoProto");
    while let Some((field, v)) = r.next()? {
        match (field, v) {
            (1, Wire::Bytes(s)) => info.name = utf8(s),
            (2, Wire::Bytes(type_proto)) => {
                let mut t = Reader::new(type_proto, "TypeProto");
                while let Some((field, v)) = t.next()? {
                    if let (1, Wire::Bytes(tensor_type)) = (field, v) {
                        let mut tt = Reader::new(tensor_type, "TypeProto.Tensor");
                        while let Some((field, v)) = tt.next()? {
                            match (field, v) {
                                (1, Wire::Varint(e)) => info.elem_type = e as i32,
                                (2, Wire::Bytes(shape)) => info.shape = Some(dims(shape)?),
                                _ => {}
                            }
                        }
                    }
                }
            }
            _ => {}
        }
    }
    Ok(info)
}

fn dims(b: &[u8]) -> std::result::Result<Vec<Dim>, String> {
    let mut out = Vec::new();
    let mut r = Reader::new(b, "TensorShapeProto");
    while let Some((field, v)) = r.next()? {
        if let (1, Wire::Bytes(d)) = (field, v) {
            let mut dim = Dim::Symbolic(String::new());
            let mut rd = Reader::new(d, "TensorShapeProto.Dimension");
            while let Some((field, v)) = rd.next()? {
                match (field, v) {
                    (1, Wire::Varint(x)) => dim = Dim::Fixed(x as usize),
                    (2, Wire::Bytes(s)) => dim = Dim::Symbolic(utf8(s)),
                    _ => {}
                }
            }
            out.push(dim);
        }
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Protobuf encoding helpers for hand-made messages.
    fn varint(mut v: u64, out: &mut Vec<u8>) {
        loop {
            let b = (v & 0x7f) as u8;
            v >>= 7;
            if v == 0 {
                out.push(b);
                return;
            }
            out.push(b | 0x80);
        }
    }
    fn bytes(field: u32, b: &[u8], out: &mut Vec<u8>) {
        varint(u64::from(field) << 3 | 2, out);
        varint(b.len() as u64, out);
        out.extend_from_slice(b);
    }
    fn int(field: u32, v: u64, out: &mut Vec<u8>) {
        varint(u64::from(field) << 3, out);
        varint(v, out);
    }

    #[test]
    fn reads_a_hand_made_model_with_packed_and_unpacked_fields() {
        let mut t = Vec::new();
        // dims unpacked, 2 × 3; data_type float; float_data packed.
        int(1, 2, &mut t);
        int(1, 3, &mut t);
        int(2, FLOAT as u64, &mut t);
        let values: Vec<u8> = (0..6).flat_map(|i| (i as f32 * 0.5).to_le_bytes()).collect();
        bytes(4, &values, &mut t);
        bytes(8, b"w", &mut t);
        let mut n = Vec::new();
        bytes(1, b"x", &mut n);
        bytes(1, b"w", &mut n);
        bytes(2, b"y", &mut n);
        bytes(4, b"MatMul", &mut n);
        let mut g = Vec::new();
        bytes(1, &n, &mut g);
        bytes(5, &t, &mut g);
        let mut m = Vec::new();
        int(1, 10, &mut m);
        bytes(7, &g, &mut m);
        let model = Model::parse(&m, Path::new("m.onnx")).unwrap();
        assert_eq!(model.ir_version, 10);
        assert_eq!(model.nodes[0].op, "MatMul");
        assert_eq!(model.nodes[0].inputs, ["x", "w"]);
        assert_eq!(model.initializers[0].dims, [2, 3]);
        assert_eq!(model.initializers[0].data, TensorData::F32(vec![0.0, 0.5, 1.0, 1.5, 2.0, 2.5]));
    }

    #[test]
    fn truncated_or_unsupported_files_are_model_errors_naming_the_problem() {
        let path = Path::new("m.onnx");
        let mut m = Vec::new();
        bytes(7, &[0x0a, 0x05, 0x01], &mut m); // a node that claims 5 bytes and has 1
        let e = Model::parse(&m, path).unwrap_err().to_string();
        assert!(e.contains("m.onnx") && e.contains("declares 5 bytes"), "{e}");
        let mut t = Vec::new();
        int(1, 2, &mut t);
        int(2, 11, &mut t); // double
        bytes(8, b"d", &mut t);
        let mut g = Vec::new();
        bytes(5, &t, &mut g);
        let mut m = Vec::new();
        bytes(7, &g, &mut m);
        let e = Model::parse(&m, path).unwrap_err().to_string();
        assert!(e.contains("tensor 'd' has element type 11"), "{e}");
        assert!(Model::parse(&[0x0b], path).unwrap_err().to_string().contains("wire type 3"));
    }
}
