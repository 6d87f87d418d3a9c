//! ONNX models written directly in their documented protobuf encoding (onnx.proto's field numbers),
//! as tensorboard.rs writes its events: a model needs a dozen message types, all written, none read.
//! A protobuf crate (prost) would turn on itertools' `use_std`, which CubeCL's macros share, and so
//! rebuild Burn for every user.
//!
//! `Graph` collects nodes and float initializers; `Graph::model` frames it as a ModelProto with one
//! opset, named inputs and outputs of dynamic batch, and string metadata.

/// ONNX's IR version 8 and operator set 17 (ONNX 1.12): what the ops below are written for.
pub const IR_VERSION: u64 = 8;
pub const OPSET: u64 = 17;

/// TensorProto.DataType.
const FLOAT: u64 = 1;
const INT64: u64 = 7;

/// A protobuf message being written: fields in order, each a key then its value.
#[derive(Default)]
struct Msg(Vec<u8>);

impl Msg {
    fn varint(&mut self, mut v: u64) {
        while v >= 0x80 {
            self.0.push(v as u8 | 0x80);
            v >>= 7;
        }
        self.0.push(v as u8);
    }

    fn key(&mut self, field: u32, wire: u64) {
        self.varint(((field as u64) << 3) | wire);
    }

    fn int(&mut self, field: u32, v: i64) -> &mut Self {
        self.key(field, 0);
        self.varint(v as u64);
        self
    }

    fn bytes(&mut self, field: u32, b: &[u8]) -> &mut Self {
        self.key(field, 2);
        self.varint(b.len() as u64);
        self.0.extend_from_slice(b);
        self
    }

    fn str(&mut self, field: u32, s: &str) -> &mut Self {
        self.bytes(field, s.as_bytes())
    }

    fn msg(&mut self, field: u32, m: &Msg) -> &mut Self {
        self.bytes(field, &m.0)
    }

    fn float(&mut self, field: u32, v: f32) -> &mut Self {
        self.key(field, 5);
        self.0.extend_from_slice(&v.to_le_bytes());
        self
    }
}

/// A node attribute (AttributeProto).
pub enum Attr {
    Int(i64),
    Float(f32),
    Ints(Vec<i64>),
}

/// A graph being built: nodes in order, constants as initializers.
#[derive(Default)]
pub struct Graph {
    nodes: Vec<Msg>,
    initializers: Vec<Msg>,
    names: usize,
}

impl Graph {
    /// A fresh value name with this prefix.
    fn name(&mut self, prefix: &str) -> String {
        self.names += 1;
        format!("{prefix}_{}", self.names)
    }

    /// A float constant of `dims` (values in row-major order); returns its name.
    pub fn floats(&mut self, prefix: &str, dims: &[usize], values: &[f32]) -> String {
        assert_eq!(dims.iter().product::<usize>(), values.len(), "{prefix}: {dims:?}");
        let name = self.name(prefix);
        let mut t = Msg::default();
        for &d in dims {
            t.int(1, d as i64);
        }
        let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        t.int(2, FLOAT as i64).str(8, &name).bytes(9, &raw);
        self.initializers.push(t);
        name
    }

    /// A 1-d int64 constant (shapes, axes, slice bounds); returns its name.
    pub fn ints(&mut self, prefix: &str, values: &[i64]) -> String {
        let name = self.name(prefix);
        let mut t = Msg::default();
        t.int(1, values.len() as i64);
        let raw: Vec<u8> = values.iter().flat_map(|v| v.to_le_bytes()).collect();
        t.int(2, INT64 as i64).str(8, &name).bytes(9, &raw);
        self.initializers.push(t);
        name
    }

    /// One node `op` of `inputs`; returns the name of its (single) output.
    pub fn op(&mut self, op: &str, inputs: &[&str], attrs: &[(&str, Attr)]) -> String {
        let out = self.name(&op.to_lowercase());
        self.node(op, inputs, &out, attrs);
        out
    }

    /// One node `op` of `inputs` writing the value named `output`.
    pub fn node(&mut self, op: &str, inputs: &[&str], output: &str, attrs: &[(&str, Attr)]) {
        let mut n = Msg::default();
        for i in inputs {
            n.str(1, i);
        }
        n.str(2, output).str(3, output).str(4, op);
        for (name, a) in attrs {
            let mut m = Msg::default();
            m.str(1, name);
            match a {
                Attr::Float(f) => m.float(2, *f).int(20, 1),
                Attr::Int(i) => m.int(3, *i).int(20, 2),
                Attr::Ints(v) => {
                    for &i in v {
                        m.int(8, i);
                    }
                    m.int(20, 7)
                }
            };
            n.msg(5, &m);
        }
        self.nodes.push(n);
    }

    /// The ModelProto: this graph with float inputs and outputs of the given shapes (None: a
    /// dynamic dimension named "batch"), and the metadata as key-value strings.
    pub fn model(
        &self,
        name: &str,
        inputs: &[(&str, Vec<Option<usize>>)],
        outputs: &[(&str, Vec<Option<usize>>)],
        metadata: &[(String, String)],
    ) -> Vec<u8> {
        let value_info = |(name, dims): &(&str, Vec<Option<usize>>)| {
            let mut shape = Msg::default();
            for d in dims {
                let mut dim = Msg::default();
                match d {
                    Some(v) => dim.int(1, *v as i64),
                    None => dim.str(2, "batch"),
                };
                shape.msg(1, &dim);
            }
            let mut tensor = Msg::default();
            tensor.int(1, FLOAT as i64).msg(2, &shape);
            let mut ty = Msg::default();
            ty.msg(1, &tensor);
            let mut v = Msg::default();
            v.str(1, name).msg(2, &ty);
            v
        };
        let mut g = Msg::default();
        for n in &self.nodes {
            g.msg(1, n);
        }
        g.str(2, name);
        for t in &self.initializers {
            g.msg(5, t);
        }
        for i in inputs {
            g.msg(11, &value_info(i));
        }
        for o in outputs {
            g.msg(12, &value_info(o));
        }
        let mut opset = Msg::default();
        opset.str(1, "").int(2, OPSET as i64);
        let mut m = Msg::default();
        m.int(1, IR_VERSION as i64).str(2, "grasp-gpu").str(3, env!("CARGO_PKG_VERSION")).msg(7, &g).msg(8, &opset);
        for (k, v) in metadata {
            let mut e = Msg::default();
            e.str(1, k).str(2, v);
            m.msg(14, &e);
        }
        m.0
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn varints_and_fields_follow_the_protobuf_encoding() {
        // the protobuf documentation's examples: 150 as field 1 is 08 96 01; "testing" as field 2
        let mut m = Msg::default();
        m.int(1, 150).str(2, "testing");
        assert_eq!(m.0, [0x08, 0x96, 0x01, 0x12, 0x07, b't', b'e', b's', b't', b'i', b'n', b'g']);
        // a negative int64 takes ten bytes (two's complement), a float its four little-endian bytes
        let mut m = Msg::default();
        m.int(3, -1).float(2, 1.0);
        assert_eq!(m.0.len(), 1 + 10 + 1 + 4);
        assert_eq!(&m.0[11..], &[0x15, 0x00, 0x00, 0x80, 0x3f]);
    }
}
