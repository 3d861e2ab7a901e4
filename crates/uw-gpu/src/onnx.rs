//! A small reader and writer for the subset of ONNX (`onnx.proto`, protobuf wire format) that our
//! networks use: `ModelProto`, `GraphProto`, `NodeProto`, `TensorProto`, `AttributeProto`,
//! `ValueInfoProto`.
//!
//! Hand-written instead of generated (`prost`/`protoc`) to keep the build free of code generation:
//! the subset is a handful of messages, and everything else in a file is skipped by wire type.
//! Field numbers are those of `onnx/onnx.proto` (IR version 3 and later).
//!
//! The reader treats its input as hostile: every length is checked against the bytes that are
//! there, every tensor's dims against [`limits`] before anything is allocated, and a tensor must
//! carry exactly the values its dims describe, so no allocation is larger than a small multiple
//! of the input. Truncated or garbage bytes give [`Error::Onnx`](crate::Error::Onnx), never a
//! panic (`tests/onnx_hostile.rs` and the property test `tests/onnx_fuzz.rs`).

use crate::error::{Error, Result, onnx as err};

/// Bounds the ONNX loader enforces before allocating (tensors here) or building a network
/// ([`crate::Network::from_onnx`]: kernels, strides, dilations, pads, scales, channels).
pub mod limits {
    /// Elements of one tensor (256 Mi, 1 GiB of `f32`).
    pub const MAX_TENSOR_ELEMENTS: usize = 1 << 28;
    /// Dimensions of one tensor.
    pub const MAX_RANK: usize = 8;
    /// Kernel size (conv or pool window) on either axis.
    pub const MAX_KERNEL: usize = 31;
    /// Stride on either axis.
    pub const MAX_STRIDE: usize = 16;
    /// Dilation on either axis.
    pub const MAX_DILATION: usize = 32;
    /// Padding on any side.
    pub const MAX_PAD: usize = 256;
    /// Channels of any value (network input, conv output).
    pub const MAX_CHANNELS: usize = 1 << 16;
    /// Nodes of one graph.
    pub const MAX_NODES: usize = 1 << 16;
}

/// ONNX `TensorProto.DataType` codes we read.
const DT_FLOAT: i32 = 1;
const DT_INT32: i32 = 6;
const DT_INT64: i32 = 7;
const DT_DOUBLE: i32 = 11;

/// A constant tensor (an initializer or a `Constant` node's value), converted to `f32` or `i64`.
#[derive(Debug, Clone, PartialEq)]
pub struct OnnxTensor {
    /// Name (empty for attribute values).
    pub name: String,
    /// Dimensions, outermost first.
    pub dims: Vec<i64>,
    /// The values; integer tensors are kept exactly as `i64`.
    pub data: TensorData,
}

/// The values of an [`OnnxTensor`].
#[derive(Debug, Clone, PartialEq)]
pub enum TensorData {
    /// `FLOAT` or `DOUBLE` (converted to `f32`).
    F32(Vec<f32>),
    /// `INT32` or `INT64`.
    I64(Vec<i64>),
}

impl OnnxTensor {
    /// Number of elements the dims describe (negative dims count as 0; saturating).
    pub fn numel(&self) -> usize {
        self.dims
            .iter()
            .map(|&d| usize::try_from(d).unwrap_or(0))
            .fold(1usize, usize::saturating_mul)
    }

    /// The values as `f32`, or an error naming the tensor.
    pub fn f32s(&self) -> Result<&[f32]> {
        match &self.data {
            TensorData::F32(v) => Ok(v),
            TensorData::I64(_) => {
                Err(err(format!("tensor `{}` is integer where floats are needed", self.name)))
            }
        }
    }

    /// The values as `i64`, or an error naming the tensor.
    pub fn i64s(&self) -> Result<&[i64]> {
        match &self.data {
            TensorData::I64(v) => Ok(v),
            TensorData::F32(_) => {
                Err(err(format!("tensor `{}` is float where integers are needed", self.name)))
            }
        }
    }
}

/// An attribute value of a node.
#[derive(Debug, Clone, PartialEq)]
pub enum AttrValue {
    /// `FLOAT`.
    Float(f32),
    /// `INT`.
    Int(i64),
    /// `STRING` (bytes, usually UTF-8).
    String(Vec<u8>),
    /// `TENSOR`.
    Tensor(OnnxTensor),
    /// `FLOATS`.
    Floats(Vec<f32>),
    /// `INTS`.
    Ints(Vec<i64>),
    /// Any other kind (graphs, sparse tensors, ...): kept so that a node using it can be refused
    /// by name rather than misread.
    Other,
}

/// One `NodeProto`.
#[derive(Debug, Clone, PartialEq)]
pub struct OnnxNode {
    /// Node name (may be empty).
    pub name: String,
    /// Operator, e.g. `Conv`.
    pub op_type: String,
    /// Operator domain; empty means the default `ai.onnx` domain.
    pub domain: String,
    /// Input value names; an empty name is an omitted optional input.
    pub inputs: Vec<String>,
    /// Output value names.
    pub outputs: Vec<String>,
    /// Attributes by name, in file order.
    pub attributes: Vec<(String, AttrValue)>,
}

impl OnnxNode {
    /// The attribute called `name`, if present.
    pub fn attr(&self, name: &str) -> Option<&AttrValue> {
        self.attributes.iter().find(|(n, _)| n == name).map(|(_, v)| v)
    }

    /// An `INTS` attribute, or `default` when absent.
    pub fn ints(&self, name: &str, default: &[i64]) -> Result<Vec<i64>> {
        match self.attr(name) {
            None => Ok(default.to_vec()),
            Some(AttrValue::Ints(v)) => Ok(v.clone()),
            Some(other) => Err(self.bad_attr(name, other)),
        }
    }

    /// An `INT` attribute, or `default` when absent.
    pub fn int(&self, name: &str, default: i64) -> Result<i64> {
        match self.attr(name) {
            None => Ok(default),
            Some(AttrValue::Int(v)) => Ok(*v),
            Some(other) => Err(self.bad_attr(name, other)),
        }
    }

    /// A `FLOAT` attribute, or `default` when absent.
    pub fn float(&self, name: &str, default: f32) -> Result<f32> {
        match self.attr(name) {
            None => Ok(default),
            Some(AttrValue::Float(v)) => Ok(*v),
            Some(other) => Err(self.bad_attr(name, other)),
        }
    }

    /// A `STRING` attribute, or `default` when absent.
    pub fn string(&self, name: &str, default: &str) -> Result<String> {
        match self.attr(name) {
            None => Ok(default.to_string()),
            Some(AttrValue::String(v)) => Ok(String::from_utf8_lossy(v).into_owned()),
            Some(other) => Err(self.bad_attr(name, other)),
        }
    }

    fn bad_attr(&self, name: &str, v: &AttrValue) -> Error {
        err(format!(
            "node `{}` ({}): attribute `{name}` has unexpected type {v:?}",
            self.name, self.op_type
        ))
    }
}

/// A graph input or output (`ValueInfoProto`) with its tensor shape where given.
#[derive(Debug, Clone, PartialEq)]
pub struct OnnxValueInfo {
    /// Value name.
    pub name: String,
    /// `TensorProto.DataType` of the elements (0 if not given).
    pub elem_type: i32,
    /// Dimensions; `None` for a symbolic or missing dimension.
    pub dims: Vec<Option<i64>>,
}

/// One `GraphProto`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct OnnxGraph {
    /// Graph name.
    pub name: String,
    /// Nodes in file order (ONNX requires topological order).
    pub nodes: Vec<OnnxNode>,
    /// Constant tensors (weights).
    pub initializers: Vec<OnnxTensor>,
    /// Graph inputs (may include initializers in older exports).
    pub inputs: Vec<OnnxValueInfo>,
    /// Graph outputs.
    pub outputs: Vec<OnnxValueInfo>,
}

/// One `ModelProto`.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct OnnxModel {
    /// IR version of the file.
    pub ir_version: i64,
    /// `(domain, version)` of each imported operator set.
    pub opsets: Vec<(String, i64)>,
    /// Producer, e.g. `pytorch`.
    pub producer_name: String,
    /// The main graph.
    pub graph: OnnxGraph,
}

impl OnnxModel {
    /// Parses a model from its protobuf bytes.
    pub fn parse(bytes: &[u8]) -> Result<Self> {
        let mut m = OnnxModel::default();
        let mut have_graph = false;
        for f in Fields::new(bytes) {
            let f = f?;
            match (f.number, f.value) {
                (1, Wire::Varint(v)) => m.ir_version = v as i64,
                (2, Wire::Bytes(b)) => m.producer_name = utf8(b),
                (7, Wire::Bytes(b)) => {
                    m.graph = parse_graph(b)?;
                    have_graph = true;
                }
                (8, Wire::Bytes(b)) => {
                    let (mut domain, mut version) = (String::new(), 0);
                    for f in Fields::new(b) {
                        match f? {
                            Field { number: 1, value: Wire::Bytes(b) } => domain = utf8(b),
                            Field { number: 2, value: Wire::Varint(v) } => version = v as i64,
                            _ => {}
                        }
                    }
                    m.opsets.push((domain, version));
                }
                _ => {}
            }
        }
        if !have_graph {
            return Err(err("no graph in the file (is it an ONNX model?)"));
        }
        Ok(m)
    }

    /// Reads and parses a model file.
    pub fn load(path: &std::path::Path) -> Result<Self> {
        let bytes =
            std::fs::read(path).map_err(|source| Error::Io { path: path.to_path_buf(), source })?;
        Self::parse(&bytes)
            .map_err(|e| Error::Format { path: path.to_path_buf(), reason: e.to_string() })
    }

    /// Version of the default (`ai.onnx`) operator set, 0 if not imported.
    pub fn default_opset(&self) -> i64 {
        self.opsets.iter().find(|(d, _)| d.is_empty() || d == "ai.onnx").map_or(0, |(_, v)| *v)
    }

    /// Encodes the model as protobuf bytes (the inverse of [`OnnxModel::parse`] for the subset).
    pub fn encode(&self) -> Vec<u8> {
        let mut out = Vec::new();
        put_varint_field(&mut out, 1, self.ir_version as u64);
        put_bytes_field(&mut out, 2, self.producer_name.as_bytes());
        put_bytes_field(&mut out, 7, &encode_graph(&self.graph));
        for (domain, version) in &self.opsets {
            let mut o = Vec::new();
            put_bytes_field(&mut o, 1, domain.as_bytes());
            put_varint_field(&mut o, 2, *version as u64);
            put_bytes_field(&mut out, 8, &o);
        }
        out
    }
}

fn utf8(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

fn parse_graph(bytes: &[u8]) -> Result<OnnxGraph> {
    let mut g = OnnxGraph::default();
    for f in Fields::new(bytes) {
        let f = f?;
        match (f.number, f.value) {
            (1, Wire::Bytes(b)) => g.nodes.push(parse_node(b)?),
            (2, Wire::Bytes(b)) => g.name = utf8(b),
            (5, Wire::Bytes(b)) => g.initializers.push(parse_tensor(b)?),
            (11, Wire::Bytes(b)) => g.inputs.push(parse_value_info(b)?),
            (12, Wire::Bytes(b)) => g.outputs.push(parse_value_info(b)?),
            _ => {}
        }
        if g.nodes.len() > limits::MAX_NODES {
            return Err(err(format!("the graph has more than {} nodes", limits::MAX_NODES)));
        }
    }
    Ok(g)
}

fn parse_node(bytes: &[u8]) -> Result<OnnxNode> {
    let mut n = OnnxNode {
        name: String::new(),
        op_type: String::new(),
        domain: String::new(),
        inputs: vec![],
        outputs: vec![],
        attributes: vec![],
    };
    for f in Fields::new(bytes) {
        let f = f?;
        match (f.number, f.value) {
            (1, Wire::Bytes(b)) => n.inputs.push(utf8(b)),
            (2, Wire::Bytes(b)) => n.outputs.push(utf8(b)),
            (3, Wire::Bytes(b)) => n.name = utf8(b),
            (4, Wire::Bytes(b)) => n.op_type = utf8(b),
            (5, Wire::Bytes(b)) => n.attributes.push(parse_attribute(b)?),
            (7, Wire::Bytes(b)) => n.domain = utf8(b),
            _ => {}
        }
    }
    Ok(n)
}

fn parse_attribute(bytes: &[u8]) -> Result<(String, AttrValue)> {
    let (mut name, mut ty) = (String::new(), 0u64);
    let (mut f32v, mut i64v, mut sv, mut tv) = (None, None, None, None);
    let (mut floats, mut ints) = (Vec::new(), Vec::new());
    let mut other = false;
    for f in Fields::new(bytes) {
        let f = f?;
        match (f.number, f.value) {
            (1, Wire::Bytes(b)) => name = utf8(b),
            (20, Wire::Varint(v)) => ty = v,
            (2, Wire::Fixed32(v)) => f32v = Some(f32::from_bits(v)),
            (3, Wire::Varint(v)) => i64v = Some(v as i64),
            (4, Wire::Bytes(b)) => sv = Some(b.to_vec()),
            (5, Wire::Bytes(b)) => tv = Some(parse_tensor(b)?),
            (7, w) => push_f32s(&mut floats, w)?,
            (8, w) => push_varints(&mut ints, w)?,
            (6 | 9..=11 | 22 | 23, _) => other = true,
            _ => {}
        }
    }
    // `type` is required since IR 3; fall back to whichever field is set for older files.
    let value = match ty {
        1 => AttrValue::Float(f32v.unwrap_or(0.0)),
        2 => AttrValue::Int(i64v.unwrap_or(0)),
        3 => AttrValue::String(sv.unwrap_or_default()),
        4 => match tv {
            Some(t) => AttrValue::Tensor(t),
            None => return Err(err(format!("attribute `{name}` of type TENSOR has no tensor"))),
        },
        6 => AttrValue::Floats(floats),
        7 => AttrValue::Ints(ints),
        0 if !other => match (f32v, i64v, sv, tv) {
            (Some(v), ..) => AttrValue::Float(v),
            (_, Some(v), ..) => AttrValue::Int(v),
            (_, _, Some(v), _) => AttrValue::String(v),
            (.., Some(t)) => AttrValue::Tensor(t),
            _ if !ints.is_empty() => AttrValue::Ints(ints),
            _ => AttrValue::Floats(floats),
        },
        _ => AttrValue::Other,
    };
    Ok((name, value))
}

fn parse_tensor(bytes: &[u8]) -> Result<OnnxTensor> {
    let (mut name, mut dims, mut dtype) = (String::new(), Vec::new(), 0i32);
    let (mut floats, mut doubles, mut ints) = (Vec::new(), Vec::<f64>::new(), Vec::new());
    let mut raw: Option<&[u8]> = None;
    let mut external = false;
    for f in Fields::new(bytes) {
        let f = f?;
        match (f.number, f.value) {
            (1, w) => push_varints(&mut dims, w)?,
            (2, Wire::Varint(v)) => dtype = v as i32,
            (4, w) => push_f32s(&mut floats, w)?,
            // int32_data and int64_data are both varints on the wire.
            (5 | 7, w) => push_varints(&mut ints, w)?,
            (8, Wire::Bytes(b)) => name = utf8(b),
            (9, Wire::Bytes(b)) => raw = Some(b),
            (10, w) => push_f64s(&mut doubles, w)?,
            (13, _) => external = true,
            (14, Wire::Varint(1)) => external = true,
            _ => {}
        }
    }
    if external {
        return Err(err(format!(
            "tensor `{name}` is stored in an external data file; export with weights embedded (files under 2 GB need no external data)"
        )));
    }
    let numel = checked_numel(&name, &dims)?;
    let elem_bytes = match dtype {
        DT_FLOAT | DT_INT32 => 4,
        DT_DOUBLE | DT_INT64 => 8,
        other => {
            return Err(err(format!(
                "tensor `{name}` has data type {other}; only float, double, int32 and int64 are supported"
            )));
        }
    };
    if let Some(r) = raw
        && Some(r.len()) != numel.checked_mul(elem_bytes)
    {
        return Err(err(format!(
            "tensor `{name}`: dims {dims:?} need {numel} values ({elem_bytes} bytes each), raw_data has {} bytes",
            r.len()
        )));
    }
    let typed_len = match dtype {
        DT_FLOAT => floats.len(),
        DT_DOUBLE => doubles.len(),
        _ => ints.len(),
    };
    if raw.is_none() && typed_len != numel {
        return Err(err(format!(
            "tensor `{name}`: dims {dims:?} need {numel} values, found {typed_len}"
        )));
    }
    let data = match dtype {
        DT_FLOAT => TensorData::F32(match raw {
            Some(r) => {
                r.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])).collect()
            }
            None => floats,
        }),
        DT_DOUBLE => TensorData::F32(match raw {
            Some(r) => r
                .chunks_exact(8)
                .map(|c| {
                    f64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]) as f32
                })
                .collect(),
            None => doubles.into_iter().map(|v| v as f32).collect(),
        }),
        DT_INT64 => TensorData::I64(match raw {
            Some(r) => r
                .chunks_exact(8)
                .map(|c| i64::from_le_bytes([c[0], c[1], c[2], c[3], c[4], c[5], c[6], c[7]]))
                .collect(),
            None => ints,
        }),
        // DT_INT32 (the only other type left).
        _ => TensorData::I64(match raw {
            Some(r) => r
                .chunks_exact(4)
                .map(|c| i64::from(i32::from_le_bytes([c[0], c[1], c[2], c[3]])))
                .collect(),
            // int32_data holds sign-extended varints; truncation restores negative values.
            None => ints.into_iter().map(|v| i64::from(v as i32)).collect(),
        }),
    };
    Ok(OnnxTensor { name, dims, data })
}

/// The element count of `dims`, or an error naming the tensor when a dim is negative, the rank
/// exceeds [`limits::MAX_RANK`] or the count exceeds [`limits::MAX_TENSOR_ELEMENTS`].
pub(crate) fn checked_numel(name: &str, dims: &[i64]) -> Result<usize> {
    if dims.len() > limits::MAX_RANK {
        return Err(err(format!(
            "tensor `{name}` has rank {}; at most {} is supported",
            dims.len(),
            limits::MAX_RANK
        )));
    }
    let mut n = 1usize;
    for &d in dims {
        let d = usize::try_from(d)
            .map_err(|_| err(format!("tensor `{name}` has a negative dimension in {dims:?}")))?;
        n = n.checked_mul(d).filter(|&n| n <= limits::MAX_TENSOR_ELEMENTS).ok_or_else(|| {
            err(format!(
                "tensor `{name}` with dims {dims:?} exceeds the loader's limit of {} elements",
                limits::MAX_TENSOR_ELEMENTS
            ))
        })?;
    }
    Ok(n)
}

fn parse_value_info(bytes: &[u8]) -> Result<OnnxValueInfo> {
    let mut vi = OnnxValueInfo { name: String::new(), elem_type: 0, dims: vec![] };
    for f in Fields::new(bytes) {
        match f? {
            Field { number: 1, value: Wire::Bytes(b) } => vi.name = utf8(b),
            Field { number: 2, value: Wire::Bytes(type_proto) } => {
                for f in Fields::new(type_proto) {
                    if let Field { number: 1, value: Wire::Bytes(tensor_type) } = f? {
                        for f in Fields::new(tensor_type) {
                            match f? {
                                Field { number: 1, value: Wire::Varint(v) } => {
                                    vi.elem_type = v as i32
                                }
                                Field { number: 2, value: Wire::Bytes(shape) } => {
                                    for f in Fields::new(shape) {
                                        if let Field { number: 1, value: Wire::Bytes(dim) } = f? {
                                            let mut d = None;
                                            for f in Fields::new(dim) {
                                                if let Field { number: 1, value: Wire::Varint(v) } =
                                                    f?
                                                {
                                                    d = Some(v as i64);
                                                }
                                            }
                                            vi.dims.push(d);
                                        }
                                    }
                                }
                                _ => {}
                            }
                        }
                    }
                }
            }
            _ => {}
        }
    }
    Ok(vi)
}

fn push_varints(out: &mut Vec<i64>, w: Wire<'_>) -> Result<()> {
    match w {
        Wire::Varint(v) => out.push(v as i64),
        Wire::Bytes(mut b) => {
            while !b.is_empty() {
                out.push(read_varint(&mut b)? as i64);
            }
        }
        _ => return Err(err("integer list with unexpected wire type")),
    }
    Ok(())
}

fn push_f32s(out: &mut Vec<f32>, w: Wire<'_>) -> Result<()> {
    match w {
        Wire::Fixed32(v) => out.push(f32::from_bits(v)),
        Wire::Bytes(b) if b.len() % 4 == 0 => {
            out.extend(b.chunks_exact(4).map(|c| f32::from_le_bytes([c[0], c[1], c[2], c[3]])))
        }
        _ => return Err(err("float list with unexpected wire type or length")),
    }
    Ok(())
}

fn push_f64s(out: &mut Vec<f64>, w: Wire<'_>) -> Result<()> {
    match w {
        Wire::Fixed64(v) => out.push(f64::from_bits(v)),
        Wire::Bytes(b) if b.len() % 8 == 0 => out
            .extend(b.chunks_exact(8).map(|c| f64::from_le_bytes(c.try_into().expect("8 bytes")))),
        _ => return Err(err("double list with unexpected wire type or length")),
    }
    Ok(())
}

/// A protobuf field value by wire type.
#[derive(Debug, Clone, Copy)]
enum Wire<'a> {
    Varint(u64),
    Fixed64(u64),
    Bytes(&'a [u8]),
    Fixed32(u32),
}

#[derive(Debug)]
struct Field<'a> {
    number: u64,
    value: Wire<'a>,
}

/// Iterator over the fields of one message.
struct Fields<'a> {
    rest: &'a [u8],
    failed: bool,
}

impl<'a> Fields<'a> {
    fn new(bytes: &'a [u8]) -> Self {
        Fields { rest: bytes, failed: false }
    }

    fn next_field(&mut self) -> Result<Field<'a>> {
        let key = read_varint(&mut self.rest)?;
        let number = key >> 3;
        let value = match key & 7 {
            0 => Wire::Varint(read_varint(&mut self.rest)?),
            1 => Wire::Fixed64(u64::from_le_bytes(
                take(&mut self.rest, 8)?.try_into().expect("8 bytes"),
            )),
            2 => {
                let len = read_varint(&mut self.rest)?;
                let len = usize::try_from(len).map_err(|_| truncated())?;
                Wire::Bytes(take(&mut self.rest, len)?)
            }
            5 => Wire::Fixed32(u32::from_le_bytes(
                take(&mut self.rest, 4)?.try_into().expect("4 bytes"),
            )),
            other => {
                return Err(err(format!(
                    "protobuf: unsupported wire type {other} (field {number})"
                )));
            }
        };
        Ok(Field { number, value })
    }
}

impl<'a> Iterator for Fields<'a> {
    type Item = Result<Field<'a>>;
    fn next(&mut self) -> Option<Self::Item> {
        if self.rest.is_empty() || self.failed {
            return None;
        }
        let r = self.next_field();
        self.failed = r.is_err();
        Some(r)
    }
}

fn truncated() -> Error {
    err("protobuf: truncated or corrupt message")
}

fn take<'a>(b: &mut &'a [u8], n: usize) -> Result<&'a [u8]> {
    if b.len() < n {
        return Err(truncated());
    }
    let (head, tail) = b.split_at(n);
    *b = tail;
    Ok(head)
}

fn read_varint(b: &mut &[u8]) -> Result<u64> {
    let mut v = 0u64;
    for shift in (0..64).step_by(7) {
        let (&byte, rest) = b.split_first().ok_or_else(truncated)?;
        *b = rest;
        v |= u64::from(byte & 0x7f) << shift;
        if byte & 0x80 == 0 {
            return Ok(v);
        }
    }
    Err(truncated())
}

// ---- writer ----

fn put_varint(out: &mut Vec<u8>, mut v: u64) {
    while v >= 0x80 {
        out.push((v as u8) | 0x80);
        v >>= 7;
    }
    out.push(v as u8);
}

fn put_key(out: &mut Vec<u8>, number: u64, wire: u64) {
    put_varint(out, (number << 3) | wire);
}

fn put_varint_field(out: &mut Vec<u8>, number: u64, v: u64) {
    put_key(out, number, 0);
    put_varint(out, v);
}

fn put_bytes_field(out: &mut Vec<u8>, number: u64, b: &[u8]) {
    put_key(out, number, 2);
    put_varint(out, b.len() as u64);
    out.extend_from_slice(b);
}

fn encode_graph(g: &OnnxGraph) -> Vec<u8> {
    let mut out = Vec::new();
    for n in &g.nodes {
        put_bytes_field(&mut out, 1, &encode_node(n));
    }
    put_bytes_field(&mut out, 2, g.name.as_bytes());
    for t in &g.initializers {
        put_bytes_field(&mut out, 5, &encode_tensor(t));
    }
    for v in &g.inputs {
        put_bytes_field(&mut out, 11, &encode_value_info(v));
    }
    for v in &g.outputs {
        put_bytes_field(&mut out, 12, &encode_value_info(v));
    }
    out
}

fn encode_node(n: &OnnxNode) -> Vec<u8> {
    let mut out = Vec::new();
    for i in &n.inputs {
        put_bytes_field(&mut out, 1, i.as_bytes());
    }
    for o in &n.outputs {
        put_bytes_field(&mut out, 2, o.as_bytes());
    }
    put_bytes_field(&mut out, 3, n.name.as_bytes());
    put_bytes_field(&mut out, 4, n.op_type.as_bytes());
    for (name, v) in &n.attributes {
        let mut a = Vec::new();
        put_bytes_field(&mut a, 1, name.as_bytes());
        match v {
            AttrValue::Float(f) => {
                put_key(&mut a, 2, 5);
                a.extend_from_slice(&f.to_le_bytes());
                put_varint_field(&mut a, 20, 1);
            }
            AttrValue::Int(i) => {
                put_varint_field(&mut a, 3, *i as u64);
                put_varint_field(&mut a, 20, 2);
            }
            AttrValue::String(s) => {
                put_bytes_field(&mut a, 4, s);
                put_varint_field(&mut a, 20, 3);
            }
            AttrValue::Tensor(t) => {
                put_bytes_field(&mut a, 5, &encode_tensor(t));
                put_varint_field(&mut a, 20, 4);
            }
            AttrValue::Floats(fs) => {
                let b: Vec<u8> = fs.iter().flat_map(|f| f.to_le_bytes()).collect();
                put_bytes_field(&mut a, 7, &b);
                put_varint_field(&mut a, 20, 6);
            }
            AttrValue::Ints(is) => {
                let mut b = Vec::new();
                for &i in is {
                    put_varint(&mut b, i as u64);
                }
                put_bytes_field(&mut a, 8, &b);
                put_varint_field(&mut a, 20, 7);
            }
            AttrValue::Other => continue,
        }
        put_bytes_field(&mut out, 5, &a);
    }
    if !n.domain.is_empty() {
        put_bytes_field(&mut out, 7, n.domain.as_bytes());
    }
    out
}

fn encode_tensor(t: &OnnxTensor) -> Vec<u8> {
    let mut out = Vec::new();
    let mut dims = Vec::new();
    for &d in &t.dims {
        put_varint(&mut dims, d as u64);
    }
    put_bytes_field(&mut out, 1, &dims);
    let (dtype, raw): (i32, Vec<u8>) = match &t.data {
        TensorData::F32(v) => (DT_FLOAT, v.iter().flat_map(|f| f.to_le_bytes()).collect()),
        TensorData::I64(v) => (DT_INT64, v.iter().flat_map(|i| i.to_le_bytes()).collect()),
    };
    put_varint_field(&mut out, 2, dtype as u64);
    put_bytes_field(&mut out, 8, t.name.as_bytes());
    if !raw.is_empty() {
        put_bytes_field(&mut out, 9, &raw);
    }
    out
}

fn encode_value_info(v: &OnnxValueInfo) -> Vec<u8> {
    let mut shape = Vec::new();
    for d in &v.dims {
        let mut dim = Vec::new();
        match d {
            Some(x) => put_varint_field(&mut dim, 1, *x as u64),
            None => put_bytes_field(&mut dim, 2, b"dyn"),
        }
        put_bytes_field(&mut shape, 1, &dim);
    }
    let mut tensor_type = Vec::new();
    put_varint_field(&mut tensor_type, 1, v.elem_type as u64);
    put_bytes_field(&mut tensor_type, 2, &shape);
    let mut type_proto = Vec::new();
    put_bytes_field(&mut type_proto, 1, &tensor_type);
    let mut out = Vec::new();
    put_bytes_field(&mut out, 1, v.name.as_bytes());
    put_bytes_field(&mut out, 2, &type_proto);
    out
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Property: encode then parse is the identity on the supported subset (exact equality).
    #[test]
    fn encode_parse_round_trip() {
        let node = OnnxNode {
            name: "c".into(),
            op_type: "Conv".into(),
            domain: String::new(),
            inputs: vec!["x".into(), "w".into(), String::new()],
            outputs: vec!["y".into()],
            attributes: vec![
                ("pads".into(), AttrValue::Ints(vec![1, 1, -1, 300])),
                ("epsilon".into(), AttrValue::Float(1e-5)),
                ("group".into(), AttrValue::Int(1)),
                ("mode".into(), AttrValue::String(b"nearest".to_vec())),
                ("scales".into(), AttrValue::Floats(vec![1.0, 2.5])),
            ],
        };
        let model = OnnxModel {
            ir_version: 8,
            opsets: vec![(String::new(), 17)],
            producer_name: "uw".into(),
            graph: OnnxGraph {
                name: "g".into(),
                nodes: vec![node],
                initializers: vec![
                    OnnxTensor {
                        name: "w".into(),
                        dims: vec![2, 1, 1, 1],
                        data: TensorData::F32(vec![0.5, -3.25]),
                    },
                    OnnxTensor {
                        name: "i".into(),
                        dims: vec![2],
                        data: TensorData::I64(vec![-7, i64::MAX]),
                    },
                ],
                inputs: vec![OnnxValueInfo {
                    name: "x".into(),
                    elem_type: 1,
                    dims: vec![Some(1), Some(1), None, None],
                }],
                outputs: vec![OnnxValueInfo { name: "y".into(), elem_type: 1, dims: vec![] }],
            },
        };
        let parsed = OnnxModel::parse(&model.encode()).unwrap();
        assert_eq!(parsed, model);
    }

    /// Property: a truncated file is an error, not a panic or a silently shorter graph.
    #[test]
    fn truncated_is_error() {
        let model = OnnxModel {
            ir_version: 8,
            graph: OnnxGraph { name: "g".into(), ..Default::default() },
            ..Default::default()
        };
        let bytes = model.encode();
        assert!(OnnxModel::parse(&bytes[..bytes.len() - 1]).is_err());
        assert!(OnnxModel::parse(b"not a model at all").is_err());
    }
}
