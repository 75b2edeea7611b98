//! The native inference path: an exported operator's ONNX graph evaluated by
//! nop itself, in float32, with no fixed per-call cost.
//!
//! The `.onnx` file stays the artefact: [`NativeGraph::compile`] reads it
//! ([`crate::neural::onnx`]), checks every node against the ops and
//! attributes this evaluator implements ([`OPS`]; anything else is a
//! [`NopError::Model`] naming the op, the node and what to do), infers every
//! shape for a fixed batch size, lays the constant right operands of the
//! matrix products out in panels of [`PANEL`] columns (the order the kernel
//! reads them in), and assigns every intermediate value a buffer (reused once
//! the value is dead). [`NativeGraph::run`] then walks the steps: no
//! allocation, no dispatch beyond one `match` per node, no copy of the
//! inputs (reshapes are views).
//!
//! The kernels are plain loops over `f32` that LLVM vectorises: a product
//! with constant weights accumulates [`PANEL`] outputs in registers over
//! the whole inner dimension, reading each weight once; `tanh`, `erf`,
//! `exp` are branch-free approximations accurate to a few ulp
//! ([`fast_exp`], [`fast_tanh`], [`fast_erf`]), so that their loops
//! vectorise too.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use crate::error::{NopError, Result};
use crate::neural::onnx::{self, Attribute, Dim, Node, TensorData};

/// The ONNX ops the native path evaluates (default domain, opset ≥ 13).
pub const OPS: &[&str] = &[
    "Add",
    "Concat",
    "Constant",
    "Conv",
    "Div",
    "Erf",
    "Flatten",
    "Gemm",
    "Identity",
    "MatMul",
    "Mul",
    "ReduceMean",
    "Relu",
    "Reshape",
    "Sigmoid",
    "Softmax",
    "Squeeze",
    "Sub",
    "Tanh",
    "Transpose",
    "Unsqueeze",
];

/// The oldest default-domain opset the evaluator implements the semantics of.
pub const MIN_OPSET: i64 = 13;

/// Most float32 intermediate values (all buffers together) a compiled graph may hold: 4 GiB.
pub const MAX_VALUES: usize = 1 << 30;

/// Output columns a product with constant weights accumulates at once.
pub const PANEL: usize = 32;

/// Where a value's data lives at run time.
#[derive(Clone, Copy, Debug, PartialEq)]
enum Src {
    /// The caller's input `i` (in the order given to `compile`).
    Input(usize),
    /// An intermediate buffer.
    Buf(usize),
    /// A float32 constant.
    Const(usize),
}

/// A float32 value at compile time: where it lives and its shape (row-major, contiguous).
#[derive(Clone, Debug)]
struct Val {
    src: Src,
    shape: Vec<usize>,
}

enum Known {
    F32(Val),
    I64(Vec<i64>),
}

/// Weights of a product `x · W` (W: k × n) in panels: panel p holds
/// W[·, p·PANEL .. (p+1)·PANEL] row by row (k rows of PANEL values, zero-padded
/// past n), so the kernel streams each panel once; `bias` likewise padded.
#[derive(Clone, Debug)]
struct Packed {
    k: usize,
    n: usize,
    panels: Vec<f32>,
    bias: Vec<f32>,
}

impl Packed {
    /// From `w(i, j)` = W[i, j] for i < k, j < n and an optional bias of n values.
    fn new(k: usize, n: usize, w: impl Fn(usize, usize) -> f32, bias: Option<&[f32]>) -> Packed {
        let count = n.div_ceil(PANEL);
        let mut panels = vec![0.0; count * k * PANEL];
        let mut padded = vec![0.0; count * PANEL];
        for p in 0..count {
            for i in 0..k {
                for l in 0..PANEL.min(n - p * PANEL) {
                    panels[(p * k + i) * PANEL + l] = w(i, p * PANEL + l);
                }
            }
        }
        if let Some(b) = bias {
            padded[..n].copy_from_slice(b);
        }
        Packed { k, n, panels, bias: padded }
    }
}

#[derive(Clone, Copy, Debug)]
enum Unary {
    Tanh,
    Erf,
    Relu,
    Sigmoid,
}

#[derive(Clone, Copy, Debug)]
enum Binary {
    Add,
    Sub,
    Mul,
    Div,
}

/// A strided matrix operand: element (r, c) of batch item b at `offset + b·batch + r·row + c·col`.
#[derive(Clone, Copy, Debug, Default)]
struct Layout {
    offset: usize,
    row: usize,
    col: usize,
}

#[derive(Debug)]
enum Step {
    /// `out = a · W (+ bias)` for `rows` rows of `a` at each (a, out) layout of `tiles`; tile t
    /// with the packed weights `packed + t % groups` (a Conv's groups, else one).
    Packed {
        a: Src,
        packed: usize,
        groups: usize,
        rows: usize,
        tiles: Vec<(Layout, Layout)>,
        out: usize,
    },
    /// `out[b] = a[b] · b[b]` (m × k by k × n), any sources, batch offsets listed.
    MatMul {
        a: Src,
        b: Src,
        m: usize,
        k: usize,
        n: usize,
        batches: Vec<(usize, usize)>,
        out: usize,
    },
    Unary {
        op: Unary,
        x: Src,
        len: usize,
        out: usize,
    },
    /// Broadcast binary op: the output's dims (collapsed to `outer` × `inner`), each input's strides.
    Binary {
        op: Binary,
        a: Src,
        b: Src,
        outer: Vec<usize>,
        a_outer: Vec<usize>,
        b_outer: Vec<usize>,
        inner: usize,
        a_inner: usize,
        b_inner: usize,
        out: usize,
    },
    Transpose {
        x: Src,
        out_shape: Vec<usize>,
        in_strides: Vec<usize>,
        out: usize,
    },
    ReduceMean {
        x: Src,
        outer: usize,
        reduce: usize,
        inner: usize,
        out: usize,
    },
    Concat {
        parts: Vec<(Src, usize)>,
        outer: usize,
        out: usize,
    },
    Softmax {
        x: Src,
        rows: usize,
        len: usize,
        out: usize,
    },
}

/// A compiled graph for one batch size: its steps, constants and buffers.
#[derive(Debug)]
pub struct NativeGraph {
    path: PathBuf,
    batch: usize,
    inputs: Vec<(String, Vec<usize>)>,
    consts: Vec<Vec<f32>>,
    packed: Vec<Packed>,
    steps: Vec<Step>,
    buffers: Vec<Vec<f32>>,
    output: Val,
    output_buffer: usize,
    /// A strided row gathered for the packed kernel (the largest k).
    scratch: Vec<f32>,
}

fn refuse(path: &Path, node: &Node, what: impl std::fmt::Display) -> NopError {
    NopError::model(
        path,
        format!("the native inference path cannot evaluate node {}: {what}; run this model with inference \"onnxruntime\"", node.label()),
    )
}

/// Values of a shape (saturating: an absurd shape is refused by the size limit, not wrapped).
fn product(shape: &[usize]) -> usize {
    shape.iter().fold(1usize, |a, &d| a.saturating_mul(d))
}

/// Normalise an axis in [-rank, rank) to [0, rank).
fn axis(path: &Path, node: &Node, a: i64, rank: usize) -> Result<usize> {
    let r = rank as i64;
    if a < -r || a >= r {
        return Err(refuse(path, node, format!("axis {a} is outside a rank-{rank} tensor")));
    }
    Ok(if a < 0 { (a + r) as usize } else { a as usize })
}

/// NumPy broadcasting of two shapes.
fn broadcast(path: &Path, node: &Node, a: &[usize], b: &[usize]) -> Result<Vec<usize>> {
    let rank = a.len().max(b.len());
    (0..rank)
        .map(|i| {
            let da = if i + a.len() >= rank { a[i + a.len() - rank] } else { 1 };
            let db = if i + b.len() >= rank { b[i + b.len() - rank] } else { 1 };
            match (da, db) {
                _ if da == db => Ok(da),
                (1, d) | (d, 1) => Ok(d),
                _ => Err(refuse(path, node, format!("shapes {a:?} and {b:?} do not broadcast"))),
            }
        })
        .collect()
}

/// Row-major strides of `shape` seen through an output of rank `rank` (0 on broadcast axes).
fn broadcast_strides(shape: &[usize], out: &[usize]) -> Vec<usize> {
    let rank = out.len();
    let mut strides = vec![0; rank];
    let mut s = 1;
    for i in (0..shape.len()).rev() {
        let o = i + rank - shape.len();
        strides[o] = if shape[i] == 1 && out[o] != 1 { 0 } else { s };
        s *= shape[i];
    }
    strides
}

fn row_major(shape: &[usize]) -> Vec<usize> {
    let mut s = vec![1; shape.len()];
    for i in (0..shape.len().saturating_sub(1)).rev() {
        s[i] = s[i + 1] * shape[i + 1];
    }
    s
}

struct Compiler<'a> {
    path: &'a Path,
    opset: i64,
    values: HashMap<String, Known>,
    consts: Vec<Vec<f32>>,
    packed: Vec<Packed>,
    steps: Vec<Step>,
    /// Buffer sizes, and whether each is free for reuse.
    buffers: Vec<(usize, bool)>,
    /// For each buffer, how many later reads remain (by value names still to be read).
    last_use: HashMap<String, usize>,
}

impl Compiler<'_> {
    fn allowed(&self, node: &Node, names: &[&str]) -> Result<()> {
        for (name, _) in &node.attributes {
            if !names.contains(&name.as_str()) {
                return Err(refuse(self.path, node, format!("it has the attribute '{name}', which the native path does not implement")));
            }
        }
        Ok(())
    }

    fn int_attr(&self, node: &Node, name: &str, default: i64) -> Result<i64> {
        match node.attribute(name) {
            None => Ok(default),
            Some(Attribute::Int(v)) => Ok(*v),
            Some(other) => Err(refuse(self.path, node, format!("attribute '{name}' is {other:?}, expected an integer"))),
        }
    }

    fn ints_attr(&self, node: &Node, name: &str) -> Result<Option<Vec<i64>>> {
        match node.attribute(name) {
            None => Ok(None),
            Some(Attribute::Ints(v)) => Ok(Some(v.clone())),
            Some(other) => Err(refuse(self.path, node, format!("attribute '{name}' is {other:?}, expected a list of integers"))),
        }
    }

    fn f32_input(&self, node: &Node, i: usize) -> Result<Val> {
        let name = node.inputs.get(i).filter(|n| !n.is_empty()).ok_or_else(|| refuse(self.path, node, format!("input {i} is missing")))?;
        match self.values.get(name) {
            Some(Known::F32(v)) => Ok(v.clone()),
            Some(Known::I64(_)) => {
                Err(refuse(self.path, node, format!("input '{name}' is an int64 tensor; the native path computes in float32")))
            }
            None => Err(refuse(
                self.path,
                node,
                format!("input '{name}' is neither a graph input, an initializer nor an earlier node's output"),
            )),
        }
    }

    fn const_ints(&self, node: &Node, i: usize) -> Result<Option<Vec<i64>>> {
        let Some(name) = node.inputs.get(i).filter(|n| !n.is_empty()) else { return Ok(None) };
        match self.values.get(name) {
            Some(Known::I64(v)) => Ok(Some(v.clone())),
            _ => {
                Err(refuse(self.path, node, format!("input '{name}' must be a constant int64 tensor (shapes and axes are fixed at load)")))
            }
        }
    }

    fn const_f32<'s>(&'s self, v: &Val) -> Option<&'s [f32]> {
        match v.src {
            Src::Const(c) => Some(&self.consts[c]),
            _ => None,
        }
    }

    /// A buffer of `len` floats for the node's output (a dead buffer reused when one is large enough).
    fn buffer(&mut self, len: usize) -> usize {
        if let Some(i) = self.buffers.iter().position(|&(size, free)| free && size >= len) {
            self.buffers[i].1 = false;
            return i;
        }
        if let Some(i) = self.buffers.iter().position(|&(_, free)| free) {
            self.buffers[i] = (len, false);
            return i;
        }
        self.buffers.push((len, false));
        self.buffers.len() - 1
    }

    fn define(&mut self, node: &Node, shape: Vec<usize>, src: Src) {
        self.values.insert(node.outputs[0].clone(), Known::F32(Val { src, shape }));
    }

    /// Mark the buffers read by `node` whose values are read by no later node as free.
    fn release(&mut self, node: &Node, index: usize, output: &str) {
        for name in &node.inputs {
            if self.last_use.get(name) == Some(&index) {
                if let Some(Known::F32(Val { src: Src::Buf(b), .. })) = self.values.get(name) {
                    let b = *b;
                    // A view of the same buffer still alive keeps it.
                    let alive = self.values.iter().any(|(n, k)| {
                        n != name
                            && matches!(k, Known::F32(Val { src: Src::Buf(x), .. }) if *x == b)
                            && self.last_use.get(n).is_some_and(|&u| u > index)
                    }) || output_uses(&self.values, output, b);
                    if !alive {
                        self.buffers[b].1 = true;
                    }
                }
            }
        }
    }

    fn node(&mut self, node: &Node) -> Result<()> {
        if !(node.domain.is_empty() || node.domain == "ai.onnx") {
            return Err(refuse(self.path, node, format!("its domain '{}' is not ONNX's default one", node.domain)));
        }
        if node.outputs.len() != 1 {
            return Err(refuse(
                self.path,
                node,
                format!("it has {} outputs; the native path evaluates one-output nodes", node.outputs.len()),
            ));
        }
        let path = self.path;
        match node.op.as_str() {
            "Constant" => {
                self.allowed(node, &["value"])?;
                let Some(Attribute::Tensor(t)) = node.attribute("value") else {
                    return Err(refuse(path, node, "a Constant without a tensor 'value'"));
                };
                let known = match &t.data {
                    TensorData::F32(v) => {
                        self.consts.push(v.clone());
                        Known::F32(Val { src: Src::Const(self.consts.len() - 1), shape: t.dims.clone() })
                    }
                    TensorData::I64(v) => Known::I64(v.clone()),
                };
                self.values.insert(node.outputs[0].clone(), known);
            }
            "Identity" => {
                self.allowed(node, &[])?;
                let x = self.f32_input(node, 0)?;
                self.define(node, x.shape, x.src);
            }
            "Reshape" => {
                self.allowed(node, &["allowzero"])?;
                let x = self.f32_input(node, 0)?;
                let allowzero = self.int_attr(node, "allowzero", 0)? != 0;
                let spec = self.const_ints(node, 1)?.ok_or_else(|| refuse(path, node, "no shape input"))?;
                let mut shape = Vec::with_capacity(spec.len());
                let mut infer = None;
                for (i, &d) in spec.iter().enumerate() {
                    match d {
                        -1 if infer.is_none() => {
                            infer = Some(i);
                            shape.push(1);
                        }
                        0 if !allowzero => shape.push(*x.shape.get(i).ok_or_else(|| {
                            refuse(path, node, format!("shape {spec:?} copies a dimension the input {:?} lacks", x.shape))
                        })?),
                        d if d >= 0 => shape.push(d as usize),
                        _ => return Err(refuse(path, node, format!("shape {spec:?} is not a valid Reshape target"))),
                    }
                }
                let total = product(&x.shape);
                if let Some(i) = infer {
                    let rest = product(&shape);
                    if rest == 0 || !total.is_multiple_of(rest) {
                        return Err(refuse(path, node, format!("cannot reshape {:?} to {spec:?}", x.shape)));
                    }
                    shape[i] = total / rest;
                }
                if product(&shape) != total {
                    return Err(refuse(path, node, format!("cannot reshape {:?} ({total} values) to {shape:?}", x.shape)));
                }
                self.define(node, shape, x.src);
            }
            "Unsqueeze" | "Squeeze" => {
                self.allowed(node, &[])?;
                let x = self.f32_input(node, 0)?;
                let axes = self.const_ints(node, 1)?;
                let shape = if node.op == "Unsqueeze" {
                    let axes = axes.ok_or_else(|| refuse(path, node, "no axes input"))?;
                    let rank = x.shape.len() + axes.len();
                    let mut axes: Vec<usize> = axes.iter().map(|&a| axis(path, node, a, rank)).collect::<Result<_>>()?;
                    axes.sort_unstable();
                    let mut shape = x.shape.clone();
                    for a in axes {
                        shape.insert(a, 1);
                    }
                    shape
                } else {
                    let rank = x.shape.len();
                    let axes: Vec<usize> = match axes {
                        Some(a) => a.iter().map(|&a| axis(path, node, a, rank)).collect::<Result<_>>()?,
                        None => (0..rank).filter(|&i| x.shape[i] == 1).collect(),
                    };
                    if axes.iter().any(|&a| x.shape[a] != 1) {
                        return Err(refuse(path, node, format!("squeezes an axis of {:?} that is not 1", x.shape)));
                    }
                    x.shape.iter().enumerate().filter(|(i, _)| !axes.contains(i)).map(|(_, &d)| d).collect()
                };
                self.define(node, shape, x.src);
            }
            "Flatten" => {
                self.allowed(node, &["axis"])?;
                let x = self.f32_input(node, 0)?;
                let a = axis(path, node, self.int_attr(node, "axis", 1)?, x.shape.len() + 1)?;
                let shape = vec![product(&x.shape[..a]), product(&x.shape[a..])];
                self.define(node, shape, x.src);
            }
            "Tanh" | "Erf" | "Relu" | "Sigmoid" => {
                self.allowed(node, &[])?;
                let x = self.f32_input(node, 0)?;
                let op = match node.op.as_str() {
                    "Tanh" => Unary::Tanh,
                    "Erf" => Unary::Erf,
                    "Relu" => Unary::Relu,
                    _ => Unary::Sigmoid,
                };
                let len = product(&x.shape);
                let out = self.buffer(len);
                self.steps.push(Step::Unary { op, x: x.src, len, out });
                self.define(node, x.shape, Src::Buf(out));
            }
            "Add" | "Sub" | "Mul" | "Div" => {
                self.allowed(node, &[])?;
                let (a, b) = (self.f32_input(node, 0)?, self.f32_input(node, 1)?);
                let shape = broadcast(path, node, &a.shape, &b.shape)?;
                if shape.len() > 9 {
                    return Err(refuse(
                        path,
                        node,
                        format!("its output has rank {}; the native path evaluates ranks up to 9", shape.len()),
                    ));
                }
                let op = match node.op.as_str() {
                    "Add" => Binary::Add,
                    "Sub" => Binary::Sub,
                    "Mul" => Binary::Mul,
                    _ => Binary::Div,
                };
                let (sa, sb) = (broadcast_strides(&a.shape, &shape), broadcast_strides(&b.shape, &shape));
                let rank = shape.len();
                let (inner, a_inner, b_inner) = if rank == 0 { (1, 0, 0) } else { (shape[rank - 1], sa[rank - 1], sb[rank - 1]) };
                let keep = rank.saturating_sub(1);
                let out = self.buffer(product(&shape));
                self.steps.push(Step::Binary {
                    op,
                    a: a.src,
                    b: b.src,
                    outer: shape[..keep].to_vec(),
                    a_outer: sa[..keep].to_vec(),
                    b_outer: sb[..keep].to_vec(),
                    inner,
                    a_inner,
                    b_inner,
                    out,
                });
                self.define(node, shape, Src::Buf(out));
            }
            "Gemm" => {
                self.allowed(node, &["alpha", "beta", "transA", "transB"])?;
                let a = self.f32_input(node, 0)?;
                let b = self.f32_input(node, 1)?;
                let alpha = match node.attribute("alpha") {
                    None => 1.0,
                    Some(Attribute::Float(v)) => *v,
                    Some(o) => return Err(refuse(path, node, format!("attribute 'alpha' is {o:?}"))),
                };
                let beta = match node.attribute("beta") {
                    None => 1.0,
                    Some(Attribute::Float(v)) => *v,
                    Some(o) => return Err(refuse(path, node, format!("attribute 'beta' is {o:?}"))),
                };
                let (ta, tb) = (self.int_attr(node, "transA", 0)? != 0, self.int_attr(node, "transB", 0)? != 0);
                if a.shape.len() != 2 || b.shape.len() != 2 {
                    return Err(refuse(path, node, format!("Gemm of shapes {:?} and {:?} (2-D expected)", a.shape, b.shape)));
                }
                let (m, k) = if ta { (a.shape[1], a.shape[0]) } else { (a.shape[0], a.shape[1]) };
                let (kb, n) = if tb { (b.shape[1], b.shape[0]) } else { (b.shape[0], b.shape[1]) };
                if k != kb {
                    return Err(refuse(path, node, format!("Gemm of shapes {:?} and {:?}: inner sizes differ", a.shape, b.shape)));
                }
                let w = self
                    .const_f32(&b)
                    .ok_or_else(|| refuse(path, node, "its B input is computed; the native path needs constant weights for Gemm"))?;
                let bias = if node.inputs.len() > 2 && !node.inputs[2].is_empty() {
                    let c = self.f32_input(node, 2)?;
                    let values = self
                        .const_f32(&c)
                        .ok_or_else(|| refuse(path, node, "its C input is computed; the native path needs a constant bias"))?;
                    let per_column: Vec<f32> = match c.shape.as_slice() {
                        [] | [1] | [1, 1] => vec![beta * values[0]; n],
                        [d] | [1, d] if *d == n => values.iter().map(|v| beta * v).collect(),
                        other => {
                            return Err(refuse(
                                path,
                                node,
                                format!("its bias has shape {other:?}; the native path adds a bias of n = {n} values or a scalar"),
                            ))
                        }
                    };
                    Some(per_column)
                } else {
                    None
                };
                let packed = Packed::new(k, n, |i, j| alpha * if tb { w[j * k + i] } else { w[i * n + j] }, bias.as_deref());
                self.packed.push(packed);
                let out = self.buffer(m * n);
                let a_layout = if ta { Layout { offset: 0, row: 1, col: m } } else { Layout { offset: 0, row: k, col: 1 } };
                self.steps.push(Step::Packed {
                    a: a.src,
                    packed: self.packed.len() - 1,
                    groups: 1,
                    rows: m,
                    tiles: vec![(a_layout, Layout { offset: 0, row: n, col: 1 })],
                    out,
                });
                self.define(node, vec![m, n], Src::Buf(out));
            }
            "MatMul" => {
                self.allowed(node, &[])?;
                let (a, b) = (self.f32_input(node, 0)?, self.f32_input(node, 1)?);
                if a.shape.len() < 2 || b.shape.len() < 2 {
                    return Err(refuse(
                        path,
                        node,
                        format!("MatMul of shapes {:?} and {:?} (the native path needs rank ≥ 2)", a.shape, b.shape),
                    ));
                }
                let (ra, rb) = (a.shape.len(), b.shape.len());
                let (m, k, kb, n) = (a.shape[ra - 2], a.shape[ra - 1], b.shape[rb - 2], b.shape[rb - 1]);
                if k != kb {
                    return Err(refuse(path, node, format!("MatMul of shapes {:?} and {:?}: inner sizes differ", a.shape, b.shape)));
                }
                let batch = broadcast(path, node, &a.shape[..ra - 2], &b.shape[..rb - 2])?;
                let mut shape = batch.clone();
                shape.extend([m, n]);
                let out = self.buffer(product(&shape));
                if let (Some(w), 2) = (self.const_f32(&b), rb) {
                    // Constant weights: every row of every batch item through the packed kernel.
                    let packed = Packed::new(k, n, |i, j| w[i * n + j], None);
                    self.packed.push(packed);
                    let rows = product(&a.shape[..ra - 1]);
                    self.steps.push(Step::Packed {
                        a: a.src,
                        packed: self.packed.len() - 1,
                        groups: 1,
                        rows,
                        tiles: vec![(Layout { offset: 0, row: k, col: 1 }, Layout { offset: 0, row: n, col: 1 })],
                        out,
                    });
                } else {
                    let (sa, sb) = (broadcast_strides(&a.shape[..ra - 2], &batch), broadcast_strides(&b.shape[..rb - 2], &batch));
                    let mut batches = Vec::with_capacity(product(&batch));
                    for flat in 0..product(&batch) {
                        let (mut rest, mut oa, mut ob) = (flat, 0, 0);
                        for d in (0..batch.len()).rev() {
                            let i = rest % batch[d];
                            rest /= batch[d];
                            oa += i * sa[d];
                            ob += i * sb[d];
                        }
                        batches.push((oa * m * k, ob * k * n));
                    }
                    self.steps.push(Step::MatMul { a: a.src, b: b.src, m, k, n, batches, out });
                }
                self.define(node, shape, Src::Buf(out));
            }
            "Conv" => {
                self.allowed(node, &["group", "pads", "auto_pad", "strides", "dilations", "kernel_shape"])?;
                let x = self.f32_input(node, 0)?;
                let w = self.f32_input(node, 1)?;
                let weights = self
                    .const_f32(&w)
                    .ok_or_else(|| refuse(path, node, "its weights are computed; the native path needs constant weights"))?
                    .to_vec();
                let groups = self.int_attr(node, "group", 1)?;
                let ones = |name: &str, value: i64| -> Result<()> {
                    if let Some(v) = self.ints_attr(node, name)? {
                        if v.iter().any(|&d| d != value) {
                            return Err(refuse(path, node, format!("attribute '{name}' is {v:?}; the native path evaluates 1×1 convolutions (kernel 1, stride 1, dilation 1, no padding)")));
                        }
                    }
                    Ok(())
                };
                ones("pads", 0)?;
                ones("strides", 1)?;
                ones("dilations", 1)?;
                ones("kernel_shape", 1)?;
                match node.attribute("auto_pad") {
                    None => {}
                    Some(Attribute::String(s)) if s == "NOTSET" || s == "VALID" => {}
                    Some(o) => return Err(refuse(path, node, format!("attribute 'auto_pad' is {o:?}"))),
                }
                if x.shape.len() < 3 || w.shape.len() != x.shape.len() || w.shape[2..].iter().any(|&d| d != 1) || groups < 1 {
                    return Err(refuse(
                        path,
                        node,
                        format!("Conv of input {:?} and weights {:?}: the native path evaluates 1×1 convolutions", x.shape, w.shape),
                    ));
                }
                let (batch, channels, out_channels) = (x.shape[0], x.shape[1], w.shape[0]);
                let g = groups as usize;
                if !channels.is_multiple_of(g) || !out_channels.is_multiple_of(g) || w.shape[1] * g != channels {
                    return Err(refuse(
                        path,
                        node,
                        format!("Conv of input {:?} and weights {:?} in {g} groups: the channels do not split", x.shape, w.shape),
                    ));
                }
                let bias = if node.inputs.len() > 2 && !node.inputs[2].is_empty() {
                    let c = self.f32_input(node, 2)?;
                    let b = self.const_f32(&c).ok_or_else(|| refuse(path, node, "its bias is computed"))?.to_vec();
                    if b.len() != out_channels {
                        return Err(refuse(path, node, format!("its bias has {} values for {out_channels} output channels", b.len())));
                    }
                    Some(b)
                } else {
                    None
                };
                let (icg, ocg) = (channels / g, out_channels / g);
                let spatial = product(&x.shape[2..]);
                // Per group: out^T (spatial × ocg) = in^T (spatial × icg) · W_g^T (icg × ocg).
                let out = self.buffer(batch * out_channels * spatial);
                let mut tiles = Vec::new();
                let first = self.packed.len();
                for group in 0..g {
                    let bias_g = bias.as_ref().map(|b| b[group * ocg..(group + 1) * ocg].to_vec());
                    self.packed.push(Packed::new(icg, ocg, |i, j| weights[(group * ocg + j) * icg + i], bias_g.as_deref()));
                }
                for b in 0..batch {
                    for group in 0..g {
                        tiles.push((
                            Layout { offset: (b * channels + group * icg) * spatial, row: 1, col: spatial },
                            Layout { offset: (b * out_channels + group * ocg) * spatial, row: 1, col: spatial },
                        ));
                    }
                }
                self.steps.push(Step::Packed { a: x.src, packed: first, groups: g, rows: spatial, tiles, out });
                let mut shape = x.shape.clone();
                shape[1] = out_channels;
                self.define(node, shape, Src::Buf(out));
            }
            "Transpose" => {
                self.allowed(node, &["perm"])?;
                let x = self.f32_input(node, 0)?;
                let rank = x.shape.len();
                if rank > 8 {
                    return Err(refuse(
                        path,
                        node,
                        format!("it transposes a rank-{rank} tensor; the native path transposes ranks up to 8"),
                    ));
                }
                let perm: Vec<usize> = match self.ints_attr(node, "perm")? {
                    Some(p) => p.iter().map(|&a| axis(path, node, a, rank)).collect::<Result<_>>()?,
                    None => (0..rank).rev().collect(),
                };
                let mut seen = perm.clone();
                seen.sort_unstable();
                if seen != (0..rank).collect::<Vec<_>>() {
                    return Err(refuse(path, node, format!("perm {perm:?} is not a permutation of 0..{rank}")));
                }
                let strides = row_major(&x.shape);
                let out_shape: Vec<usize> = perm.iter().map(|&p| x.shape[p]).collect();
                let in_strides: Vec<usize> = perm.iter().map(|&p| strides[p]).collect();
                let out = self.buffer(product(&out_shape));
                self.steps.push(Step::Transpose { x: x.src, out_shape: out_shape.clone(), in_strides, out });
                self.define(node, out_shape, Src::Buf(out));
            }
            "ReduceMean" => {
                let from_input = self.opset >= 18;
                self.allowed(node, if from_input { &["keepdims", "noop_with_empty_axes"] } else { &["keepdims", "axes"] })?;
                let x = self.f32_input(node, 0)?;
                let rank = x.shape.len();
                let axes = if from_input { self.const_ints(node, 1)? } else { self.ints_attr(node, "axes")? };
                let keep = self.int_attr(node, "keepdims", 1)? != 0;
                let mut axes: Vec<usize> = match axes {
                    Some(a) if !a.is_empty() => a.iter().map(|&a| axis(path, node, a, rank)).collect::<Result<_>>()?,
                    _ if self.int_attr(node, "noop_with_empty_axes", 0)? != 0 => Vec::new(),
                    _ => (0..rank).collect(),
                };
                axes.sort_unstable();
                axes.dedup();
                let (lo, hi) = (axes.first().copied().unwrap_or(0), axes.last().map(|&a| a + 1).unwrap_or(0));
                if hi - lo != axes.len() {
                    return Err(refuse(
                        path,
                        node,
                        format!("it reduces the axes {axes:?}, which are not adjacent; the native path reduces one run of adjacent axes"),
                    ));
                }
                let (outer, reduce, inner) = (product(&x.shape[..lo]), product(&x.shape[lo..hi]), product(&x.shape[hi..]));
                if reduce == 0 {
                    return Err(refuse(path, node, format!("it reduces an empty axis of {:?}", x.shape)));
                }
                let shape: Vec<usize> =
                    x.shape.iter().enumerate().filter_map(|(i, &d)| if axes.contains(&i) { keep.then_some(1) } else { Some(d) }).collect();
                let out = self.buffer(outer * inner);
                self.steps.push(Step::ReduceMean { x: x.src, outer, reduce, inner, out });
                self.define(node, shape, Src::Buf(out));
            }
            "Concat" => {
                self.allowed(node, &["axis"])?;
                if node.inputs.is_empty() {
                    return Err(refuse(path, node, "a Concat of no inputs"));
                }
                let parts: Vec<Val> = (0..node.inputs.len()).map(|i| self.f32_input(node, i)).collect::<Result<_>>()?;
                let rank = parts[0].shape.len();
                let a = axis(path, node, self.int_attr(node, "axis", i64::MAX)?, rank)?;
                let mut shape = parts[0].shape.clone();
                shape[a] = 0;
                for p in &parts {
                    if p.shape.len() != rank || p.shape.iter().enumerate().any(|(i, &d)| i != a && d != parts[0].shape[i]) {
                        return Err(refuse(
                            path,
                            node,
                            format!("inputs of shapes {:?} and {:?} do not concatenate on axis {a}", parts[0].shape, p.shape),
                        ));
                    }
                    shape[a] += p.shape[a];
                }
                let outer = product(&shape[..a]);
                let out = self.buffer(product(&shape));
                self.steps.push(Step::Concat { parts: parts.iter().map(|p| (p.src, product(&p.shape[a..]))).collect(), outer, out });
                self.define(node, shape, Src::Buf(out));
            }
            "Softmax" => {
                self.allowed(node, &["axis"])?;
                let x = self.f32_input(node, 0)?;
                let rank = x.shape.len();
                let a = axis(path, node, self.int_attr(node, "axis", -1)?, rank)?;
                if a + 1 != rank {
                    return Err(refuse(
                        path,
                        node,
                        format!("Softmax over axis {a} of a rank-{rank} tensor; the native path takes it over the last axis"),
                    ));
                }
                let len = x.shape[a];
                let out = self.buffer(product(&x.shape));
                self.steps.push(Step::Softmax { x: x.src, rows: product(&x.shape[..a]), len, out });
                self.define(node, x.shape, Src::Buf(out));
            }
            other => {
                return Err(refuse(path, node, format!("the op '{other}' is not one it implements ({})", OPS.join(", "))));
            }
        }
        Ok(())
    }
}

fn output_uses(values: &HashMap<String, Known>, output: &str, b: usize) -> bool {
    matches!(values.get(output), Some(Known::F32(Val { src: Src::Buf(x), .. })) if *x == b)
}

impl NativeGraph {
    /// Compile `model` (read from `path`) for the inputs `inputs` (name, shape
    /// with the batch axis first, in the order [`run`](NativeGraph::run) takes
    /// them) and the one output `output` of shape `output_shape` (its first
    /// axis the batch). The graph's declared inputs must be exactly these, of
    /// these shapes (a symbolic first axis is the batch); every node must be
    /// one the native path evaluates.
    pub fn compile(model: &onnx::Model, path: &Path, inputs: &[(&str, Vec<usize>)], output: (&str, Vec<usize>)) -> Result<NativeGraph> {
        let opset = model.opsets.iter().find(|(d, _)| d.is_empty() || d == "ai.onnx").map(|(_, v)| *v).unwrap_or(0);
        if opset < MIN_OPSET {
            return Err(NopError::model(path, format!("the graph's default opset is {opset}; the native path implements opset ≥ {MIN_OPSET} (export with a newer opset, or use inference \"onnxruntime\")")));
        }
        let batch = inputs.first().map(|(_, s)| s[0]).unwrap_or(1);
        let initialized: std::collections::HashSet<&str> = model.initializers.iter().map(|t| t.name.as_str()).collect();
        let declared: Vec<&onnx::ValueInfo> = model.inputs.iter().filter(|i| !initialized.contains(i.name.as_str())).collect();
        let names: Vec<&str> = declared.iter().map(|i| i.name.as_str()).collect();
        if declared.len() != inputs.len() {
            return Err(NopError::model(
                path,
                format!("the graph has {} inputs {names:?}, the card's contract has {}", declared.len(), inputs.len()),
            ));
        }
        let check_shape = |kind: &str, info: &onnx::ValueInfo, want: &[usize]| -> Result<()> {
            if info.elem_type != onnx::FLOAT {
                return Err(NopError::model(path, format!("{kind} '{}' has element type {}, expected float32", info.name, info.elem_type)));
            }
            if let Some(shape) = &info.shape {
                let fits = shape.len() == want.len()
                    && shape.iter().zip(want).enumerate().all(|(i, (d, &w))| match d {
                        Dim::Fixed(v) => *v == w,
                        Dim::Symbolic(_) => i == 0,
                    });
                if !fits {
                    return Err(NopError::model(
                        path,
                        format!("{kind} '{}' has shape {shape:?}, the card implies {want:?} (first axis: batch)", info.name),
                    ));
                }
            }
            Ok(())
        };
        let mut c = Compiler {
            path,
            opset,
            values: HashMap::new(),
            consts: Vec::new(),
            packed: Vec::new(),
            steps: Vec::new(),
            buffers: Vec::new(),
            last_use: HashMap::new(),
        };
        for (i, (name, shape)) in inputs.iter().enumerate() {
            let info = declared
                .iter()
                .find(|d| d.name == *name)
                .ok_or_else(|| NopError::model(path, format!("the graph has no input '{name}' (it has {names:?})")))?;
            check_shape("input", info, shape)?;
            c.values.insert(name.to_string(), Known::F32(Val { src: Src::Input(i), shape: shape.clone() }));
        }
        for t in &model.initializers {
            let known = match &t.data {
                TensorData::F32(v) => {
                    c.consts.push(v.clone());
                    Known::F32(Val { src: Src::Const(c.consts.len() - 1), shape: t.dims.clone() })
                }
                TensorData::I64(v) => Known::I64(v.clone()),
            };
            c.values.insert(t.name.clone(), known);
        }
        for (index, node) in model.nodes.iter().enumerate() {
            for name in &node.inputs {
                c.last_use.insert(name.clone(), index);
            }
        }
        let out_info = model.outputs.iter().find(|o| o.name == output.0).ok_or_else(|| {
            let names: Vec<&str> = model.outputs.iter().map(|o| o.name.as_str()).collect();
            NopError::model(path, format!("the graph has no output '{}' (it has {names:?})", output.0))
        })?;
        check_shape("output", out_info, &output.1)?;
        for (index, node) in model.nodes.iter().enumerate() {
            c.node(node)?;
            c.release(node, index, output.0);
        }
        let out = match c.values.get(output.0) {
            Some(Known::F32(v)) => v.clone(),
            _ => return Err(NopError::model(path, format!("the graph's output '{}' is not computed by its nodes", output.0))),
        };
        let values: usize = c.buffers.iter().map(|&(len, _)| len).sum();
        if values > MAX_VALUES {
            return Err(NopError::model(
                path,
                format!(
                    "the graph's intermediate values need {values} floats at batch {batch}, beyond the native path's limit {MAX_VALUES}"
                ),
            ));
        }
        let Src::Buf(output_buffer) = out.src else {
            return Err(NopError::model(
                path,
                format!("the graph's output '{}' is one of its inputs or constants, not computed", output.0),
            ));
        };
        if out.shape != output.1 {
            return Err(NopError::model(
                path,
                format!("the graph computes '{}' of shape {:?}, the card implies {:?}", output.0, out.shape, output.1),
            ));
        }
        Ok(NativeGraph {
            path: path.to_path_buf(),
            batch,
            inputs: inputs.iter().map(|(n, s)| (n.to_string(), s.clone())).collect(),
            buffers: c.buffers.iter().map(|&(len, _)| vec![0.0; len]).collect(),
            scratch: vec![0.0; c.packed.iter().map(|p| p.k).max().unwrap_or(0)],
            consts: c.consts,
            packed: c.packed,
            steps: c.steps,
            output: out,
            output_buffer,
        })
    }

    /// The batch size it was compiled for.
    pub fn batch(&self) -> usize {
        self.batch
    }

    /// Bytes of weights and buffers it holds.
    pub fn bytes(&self) -> usize {
        4 * (self.consts.iter().map(Vec::len).sum::<usize>()
            + self.packed.iter().map(|p| p.panels.len() + p.bias.len()).sum::<usize>()
            + self.buffers.iter().map(Vec::len).sum::<usize>())
    }

    /// Evaluate on `inputs` (in the order and of the sizes given to
    /// [`compile`](NativeGraph::compile)); returns the output, row-major.
    /// Allocates nothing.
    pub fn run(&mut self, inputs: &[&[f32]]) -> Result<&[f32]> {
        if inputs.len() != self.inputs.len() {
            return Err(NopError::model(&self.path, format!("run() with {} inputs, the graph takes {}", inputs.len(), self.inputs.len())));
        }
        for (x, (name, shape)) in inputs.iter().zip(&self.inputs) {
            crate::error::check_len(name, x.len(), product(shape))?;
        }
        let NativeGraph { consts, packed, steps, buffers, scratch, .. } = self;
        for step in steps.iter() {
            let out_index = match step {
                Step::Packed { out, .. }
                | Step::MatMul { out, .. }
                | Step::Unary { out, .. }
                | Step::Binary { out, .. }
                | Step::Transpose { out, .. }
                | Step::ReduceMean { out, .. }
                | Step::Concat { out, .. }
                | Step::Softmax { out, .. } => *out,
            };
            let mut out = std::mem::take(&mut buffers[out_index]);
            execute(step, &Sources { inputs, buffers, consts }, packed, &mut out, scratch);
            buffers[out_index] = out;
        }
        let len = product(&self.output.shape);
        Ok(&self.buffers[self.output_buffer][..len])
    }
}

/// The data of every source during a run.
struct Sources<'a> {
    inputs: &'a [&'a [f32]],
    buffers: &'a [Vec<f32>],
    consts: &'a [Vec<f32>],
}

impl<'a> Sources<'a> {
    fn get(&self, s: Src) -> &'a [f32] {
        match s {
            Src::Input(i) => self.inputs[i],
            Src::Buf(b) => &self.buffers[b],
            Src::Const(c) => &self.consts[c],
        }
    }
}

fn execute(step: &Step, get: &Sources<'_>, packed: &[Packed], out: &mut [f32], scratch: &mut [f32]) {
    match step {
        Step::Packed { a, packed: first, groups, rows, tiles, .. } => {
            let a = get.get(*a);
            for (t, (la, lo)) in tiles.iter().enumerate() {
                gemm_packed(a, *la, *rows, &packed[*first + t % groups], out, *lo, scratch);
            }
        }
        Step::MatMul { a, b, m, k, n, batches, .. } => {
            let (a, b) = (get.get(*a), get.get(*b));
            for (i, &(oa, ob)) in batches.iter().enumerate() {
                matmul(&a[oa..oa + m * k], &b[ob..ob + k * n], *m, *k, *n, &mut out[i * m * n..(i + 1) * m * n]);
            }
        }
        Step::Unary { op, x, len, .. } => {
            let (x, out) = (&get.get(*x)[..*len], &mut out[..*len]);
            match op {
                Unary::Tanh => map(x, out, fast_tanh),
                Unary::Erf => map(x, out, fast_erf),
                Unary::Relu => map(x, out, |v| v.max(0.0)),
                Unary::Sigmoid => map(x, out, |v| 1.0 / (1.0 + fast_exp(-v))),
            }
        }
        Step::Binary { op, a, b, outer, a_outer, b_outer, inner, a_inner, b_inner, .. } => {
            let (a, b) = (get.get(*a), get.get(*b));
            let args = BinaryArgs { a, b, outer, a_outer, b_outer, inner: *inner, a_inner: *a_inner, b_inner: *b_inner };
            match op {
                Binary::Add => binary(&args, out, |x, y| x + y),
                Binary::Sub => binary(&args, out, |x, y| x - y),
                Binary::Mul => binary(&args, out, |x, y| x * y),
                Binary::Div => binary(&args, out, |x, y| x / y),
            }
        }
        Step::Transpose { x, out_shape, in_strides, .. } => transpose(get.get(*x), out_shape, in_strides, out),
        Step::ReduceMean { x, outer, reduce, inner, .. } => {
            let (x, inner) = (get.get(*x), *inner);
            let scale = 1.0 / *reduce as f32;
            for (o, dst) in out[..outer * inner].chunks_exact_mut(inner.max(1)).enumerate() {
                let block = &x[o * reduce * inner..(o + 1) * reduce * inner];
                dst.copy_from_slice(&block[..inner]);
                for chunk in block[inner..].chunks_exact(inner) {
                    for (d, s) in dst.iter_mut().zip(chunk) {
                        *d += *s;
                    }
                }
                for d in dst.iter_mut() {
                    *d *= scale;
                }
            }
        }
        Step::Concat { parts, outer, .. } => {
            let total: usize = parts.iter().map(|p| p.1).sum();
            let mut at = 0;
            for &(src, chunk) in parts {
                let x = get.get(src);
                for o in 0..*outer {
                    out[o * total + at..o * total + at + chunk].copy_from_slice(&x[o * chunk..(o + 1) * chunk]);
                }
                at += chunk;
            }
        }
        Step::Softmax { x, rows, len, .. } => {
            let x = get.get(*x);
            for r in 0..*rows {
                let (src, dst) = (&x[r * len..(r + 1) * len], &mut out[r * len..(r + 1) * len]);
                let max = src.iter().fold(f32::NEG_INFINITY, |m, &v| m.max(v));
                let mut sum = 0.0;
                for (d, &s) in dst.iter_mut().zip(src) {
                    *d = fast_exp(s - max);
                    sum += *d;
                }
                let inv = 1.0 / sum;
                for d in dst.iter_mut() {
                    *d *= inv;
                }
            }
        }
    }
}

#[inline]
fn map(x: &[f32], out: &mut [f32], f: impl Fn(f32) -> f32) {
    for (o, &v) in out.iter_mut().zip(x) {
        *o = f(v);
    }
}

/// One row through one panel: `init + Σ_i a[i] · panel[i]`, PANEL sums kept in registers
/// (no bounds check or early exit inside the loop, so nothing forces them to memory).
#[inline(always)]
fn panel_row(a: &[f32], panel: &[[f32; PANEL]], init: &[f32; PANEL]) -> [f32; PANEL] {
    let mut acc = *init;
    for (x, w) in a.iter().zip(panel) {
        for l in 0..PANEL {
            acc[l] += x * w[l];
        }
    }
    acc
}

/// `out(r, ·) = a(r, ·) · W + bias` for r < rows, W packed; a's and out's elements at their
/// layouts (a strided row is first gathered into `scratch`, k values).
fn gemm_packed(a: &[f32], la: Layout, rows: usize, p: &Packed, out: &mut [f32], lo: Layout, scratch: &mut [f32]) {
    let (k, n) = (p.k, p.n);
    let (panels, _) = p.panels.as_chunks::<PANEL>();
    let (bias, _) = p.bias.as_chunks::<PANEL>();
    let store = |out: &mut [f32], r: usize, index: usize, acc: &[f32; PANEL]| {
        let j0 = index * PANEL;
        let width = PANEL.min(n - j0);
        let o = lo.offset + r * lo.row + j0 * lo.col;
        if lo.col == 1 {
            out[o..o + width].copy_from_slice(&acc[..width]);
        } else {
            for (l, v) in acc[..width].iter().enumerate() {
                out[o + l * lo.col] = *v;
            }
        }
    };
    if la.col == 1 && rows > 1 {
        // Contiguous rows (a batch): panel by panel, so that each panel (k × PANEL floats) is
        // read from memory once and from L1 for every further row.
        for (index, (panel, b)) in panels.chunks_exact(k.max(1)).zip(bias).enumerate() {
            for r in 0..rows {
                let base = la.offset + r * la.row;
                store(out, r, index, &panel_row(&a[base..base + k], panel, b));
            }
        }
        return;
    }
    for r in 0..rows {
        let base = la.offset + r * la.row;
        let row: &[f32] = if la.col == 1 {
            &a[base..base + k]
        } else {
            for (i, s) in scratch[..k].iter_mut().enumerate() {
                *s = a[base + i * la.col];
            }
            &scratch[..k]
        };
        for (index, (panel, b)) in panels.chunks_exact(k.max(1)).zip(bias).enumerate() {
            store(out, r, index, &panel_row(row, panel, b));
        }
    }
}

/// `out (m × n) = a (m × k) · b (k × n)`, all row-major: PANEL outputs accumulated at a time.
fn matmul(a: &[f32], b: &[f32], m: usize, k: usize, n: usize, out: &mut [f32]) {
    for i in 0..m {
        let row = &a[i * k..(i + 1) * k];
        let mut j = 0;
        while j + PANEL <= n {
            let mut acc = [0.0f32; PANEL];
            for (kk, &x) in row.iter().enumerate() {
                let Some(w) = b[kk * n + j..].first_chunk::<PANEL>() else { break };
                for l in 0..PANEL {
                    acc[l] += x * w[l];
                }
            }
            out[i * n + j..i * n + j + PANEL].copy_from_slice(&acc);
            j += PANEL;
        }
        if j < n {
            let width = n - j;
            let mut acc = [0.0f32; PANEL];
            for (kk, &x) in row.iter().enumerate() {
                let w = &b[kk * n + j..kk * n + n];
                for (s, &v) in acc[..width].iter_mut().zip(w) {
                    *s += x * v;
                }
            }
            out[i * n + j..i * n + n].copy_from_slice(&acc[..width]);
        }
    }
}

struct BinaryArgs<'a> {
    a: &'a [f32],
    b: &'a [f32],
    outer: &'a [usize],
    a_outer: &'a [usize],
    b_outer: &'a [usize],
    inner: usize,
    a_inner: usize,
    b_inner: usize,
}

#[inline]
fn binary(p: &BinaryArgs<'_>, out: &mut [f32], f: impl Fn(f32, f32) -> f32 + Copy) {
    let count: usize = p.outer.iter().product();
    let inner = p.inner;
    let mut index = [0usize; 8];
    let rank = p.outer.len();
    let (mut oa, mut ob) = (0usize, 0usize);
    for row in 0..count {
        let dst = &mut out[row * inner..(row + 1) * inner];
        match (p.a_inner, p.b_inner) {
            (1, 1) => {
                for ((d, &x), &y) in dst.iter_mut().zip(&p.a[oa..oa + inner]).zip(&p.b[ob..ob + inner]) {
                    *d = f(x, y);
                }
            }
            (1, _) => {
                let y = p.b[ob];
                for (d, &x) in dst.iter_mut().zip(&p.a[oa..oa + inner]) {
                    *d = f(x, y);
                }
            }
            (_, 1) => {
                let x = p.a[oa];
                for (d, &y) in dst.iter_mut().zip(&p.b[ob..ob + inner]) {
                    *d = f(x, y);
                }
            }
            _ => dst.fill(f(p.a[oa], p.b[ob])),
        }
        // The next row's offsets: an odometer over the outer axes (rank ≤ 8 is checked at compile).
        for d in (0..rank).rev() {
            index[d] += 1;
            oa += p.a_outer[d];
            ob += p.b_outer[d];
            if index[d] < p.outer[d] {
                break;
            }
            oa -= p.a_outer[d] * index[d];
            ob -= p.b_outer[d] * index[d];
            index[d] = 0;
        }
    }
}

fn transpose(x: &[f32], shape: &[usize], in_strides: &[usize], out: &mut [f32]) {
    let rank = shape.len();
    let total: usize = shape.iter().product();
    if rank == 0 || total == 0 {
        out[..total].copy_from_slice(&x[..total]);
        return;
    }
    let mut index = [0usize; 8];
    let mut offset = 0usize;
    let (last, stride) = (shape[rank - 1], in_strides[rank - 1]);
    let mut o = 0;
    while o < total {
        for l in 0..last {
            out[o + l] = x[offset + l * stride];
        }
        o += last;
        for d in (0..rank - 1).rev() {
            index[d] += 1;
            offset += in_strides[d];
            if index[d] < shape[d] {
                break;
            }
            offset -= in_strides[d] * index[d];
            index[d] = 0;
        }
    }
}

/// e^x in float32 to about 2 ulp over the whole range (x clamped to [-87, 88]):
/// x = k·ln 2 + r with |r| ≤ ln 2 / 2 (ln 2 split in two parts), e^r by its
/// degree-7 Taylor polynomial, 2^k through the exponent bits. Branch-free, so
/// its loops vectorise.
#[inline(always)]
pub fn fast_exp(x: f32) -> f32 {
    const LN2_HI: f32 = 0.693_145_75;
    const LN2_LO: f32 = 1.428_606_8e-6;
    // 1.5·2^23: adding and subtracting it rounds to the nearest integer.
    const ROUND: f32 = 12_582_912.0;
    let x = x.clamp(-87.0, 88.0);
    let shifted = x * std::f32::consts::LOG2_E + ROUND;
    let k = shifted - ROUND;
    let r = (x - k * LN2_HI) - k * LN2_LO;
    let p = 1.0 + r * (1.0 + r * (0.5 + r * (1.0 / 6.0 + r * (1.0 / 24.0 + r * (1.0 / 120.0 + r * (1.0 / 720.0 + r * (1.0 / 5040.0)))))));
    // k's bits: `shifted` is ROUND + k exactly, so its low bits hold k (two's complement), and
    // 2^k is the float with exponent field k + 127 (1 ≤ k + 127 ≤ 254 after the clamp). Integer
    // arithmetic on the bits, not a float-to-int conversion, so the loop vectorises.
    let k_bits = shifted.to_bits().wrapping_sub(ROUND.to_bits());
    let scale = f32::from_bits(k_bits.wrapping_add(127) << 23);
    p * scale
}

/// tanh in float32: its odd Taylor polynomial below |x| = 0.125 (relative
/// error about 1e-12 before rounding), else 1 − 2/(e^{2|x|} + 1) with the sign
/// restored (absolute error about 1e-7); ±1 beyond |x| = 10.
#[inline(always)]
pub fn fast_tanh(x: f32) -> f32 {
    let a = x.abs().min(10.0);
    let x2 = x * x;
    let small = x * (1.0 + x2 * (-1.0 / 3.0 + x2 * (2.0 / 15.0 + x2 * (-17.0 / 315.0 + x2 * (62.0 / 2835.0)))));
    let e = fast_exp(2.0 * a);
    let large = (1.0 - 2.0 / (e + 1.0)).copysign(x);
    if a < 0.125 {
        small
    } else {
        large
    }
}

/// erf in float32: its Maclaurin series below |x| = 0.5 (7 terms, truncation
/// below 1e-9), else Abramowitz & Stegun 7.1.26 (absolute error ≤ 1.5e-7 in exact
/// arithmetic, below 5e-7 in float32: `fast_functions_are_accurate_to_float32_tolerance`);
/// ±1 beyond |x| = 4.
#[inline(always)]
pub fn fast_erf(x: f32) -> f32 {
    const TWO_OVER_SQRT_PI: f32 = std::f32::consts::FRAC_2_SQRT_PI;
    let a = x.abs().min(4.0);
    let x2 = x * x;
    let series = TWO_OVER_SQRT_PI
        * x
        * (1.0
            + x2 * (-1.0 / 3.0 + x2 * (1.0 / 10.0 + x2 * (-1.0 / 42.0 + x2 * (1.0 / 216.0 + x2 * (-1.0 / 1320.0 + x2 * (1.0 / 9360.0)))))));
    let t = 1.0 / (1.0 + 0.327_591_1 * a);
    let poly = t * (0.254_829_6 + t * (-0.284_496_74 + t * (1.421_413_7 + t * (-1.453_152_1 + t * 1.061_405_4))));
    let tail = (1.0 - poly * fast_exp(-a * a)).copysign(x);
    if a < 0.5 {
        series
    } else {
        tail
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// erf in float64: its Maclaurin series for |x| ≤ 2.5, else 1 − erfc by erfc's continued fraction.
    fn erf64(x: f64) -> f64 {
        if x.abs() > 2.5 {
            let a = x.abs();
            let mut f = a;
            for n in (1..200).rev() {
                f = a + (n as f64 / 2.0) / f;
            }
            return (1.0 - (-a * a).exp() / (std::f64::consts::PI.sqrt() * f)).copysign(x);
        }
        let (mut term, mut sum, x2) = (x, x, x * x);
        for n in 1..200 {
            term *= -x2 / n as f64;
            sum += term / (2 * n + 1) as f64;
        }
        sum * 2.0 / std::f64::consts::PI.sqrt()
    }

    #[test]
    fn fast_functions_are_accurate_to_float32_tolerance() {
        let (mut e_exp, mut e_tanh, mut e_erf) = (0.0f64, 0.0f64, 0.0f64);
        for i in -60_000..=60_000 {
            let x = i as f32 * 1e-4; // [-6, 6]
            let exp = (x as f64).exp();
            e_exp = e_exp.max(((fast_exp(x) as f64) - exp).abs() / exp);
            e_tanh = e_tanh.max(((fast_tanh(x) as f64) - (x as f64).tanh()).abs());
            e_erf = e_erf.max(((fast_erf(x) as f64) - erf64(x as f64)).abs());
        }
        for i in -870..=880 {
            let x = i as f32 * 0.1;
            let exp = (x as f64).exp();
            e_exp = e_exp.max(((fast_exp(x) as f64) - exp).abs() / exp);
        }
        assert!(e_exp < 4e-7, "exp relative error {e_exp}");
        assert!(e_tanh < 2e-7, "tanh absolute error {e_tanh}");
        assert!(e_erf < 5e-7, "erf absolute error {e_erf}");
        // Small arguments keep their relative accuracy (the series branches).
        for x in [1e-6f32, 1e-3, 0.1] {
            assert!(((fast_tanh(x) as f64) / (x as f64).tanh() - 1.0).abs() < 1e-6, "tanh({x})");
            assert!(((fast_erf(x) as f64) / erf64(x as f64) - 1.0).abs() < 1e-6, "erf({x})");
        }
        assert_eq!(fast_tanh(30.0), 1.0);
        assert_eq!(fast_erf(-30.0), -1.0);
        assert_eq!(fast_exp(-200.0), fast_exp(-87.0));
    }

    #[test]
    fn kernels_match_naive_loops() {
        // a (3 × 37) · W (37 × 45) + bias, packed, against the triple loop.
        let (m, k, n) = (3, 37, 45);
        let a: Vec<f32> = (0..m * k).map(|i| ((i * 7) % 11) as f32 * 0.1 - 0.5).collect();
        let w: Vec<f32> = (0..k * n).map(|i| ((i * 5) % 13) as f32 * 0.05 - 0.3).collect();
        let bias: Vec<f32> = (0..n).map(|j| j as f32 * 0.01).collect();
        let p = Packed::new(k, n, |i, j| w[i * n + j], Some(&bias));
        let mut out = vec![0.0; m * n];
        gemm_packed(&a, Layout { offset: 0, row: k, col: 1 }, m, &p, &mut out, Layout { offset: 0, row: n, col: 1 }, &mut [0.0; 64]);
        let mut plain = vec![0.0; m * n];
        matmul(&a, &w, m, k, n, &mut plain);
        for i in 0..m {
            for j in 0..n {
                let want: f64 = (0..k).map(|kk| a[i * k + kk] as f64 * w[kk * n + j] as f64).sum::<f64>();
                assert!((out[i * n + j] as f64 - want - bias[j] as f64).abs() < 1e-5);
                assert!((plain[i * n + j] as f64 - want).abs() < 1e-5);
            }
        }
        // A transposed: out^T through strided layouts gives the same numbers.
        let mut at = vec![0.0; m * k];
        for i in 0..m {
            for kk in 0..k {
                at[kk * m + i] = a[i * k + kk];
            }
        }
        let mut out_t = vec![0.0; n * m];
        gemm_packed(&at, Layout { offset: 0, row: 1, col: m }, m, &p, &mut out_t, Layout { offset: 0, row: 1, col: m }, &mut [0.0; 64]);
        for i in 0..m {
            for j in 0..n {
                assert_eq!(out_t[j * m + i], out[i * n + j]);
            }
        }
        // Transpose of a (2, 3, 4) by perm (2, 0, 1).
        let x: Vec<f32> = (0..24).map(|i| i as f32).collect();
        let mut y = vec![0.0; 24];
        transpose(&x, &[4, 2, 3], &[1, 12, 4], &mut y);
        for c in 0..4 {
            for a in 0..2 {
                for b in 0..3 {
                    assert_eq!(y[(c * 2 + a) * 3 + b], x[(a * 3 + b) * 4 + c]);
                }
            }
        }
    }
}
