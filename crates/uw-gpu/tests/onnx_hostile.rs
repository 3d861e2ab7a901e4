//! Hostile ONNX models, each built here byte for byte: the loader must return an error naming
//! the problem (never panic, never allocate what the dims ask for), within `onnx::limits`.

use uw_gpu::onnx::{
    AttrValue, OnnxGraph, OnnxModel, OnnxNode, OnnxTensor, OnnxValueInfo, TensorData, limits,
};
use uw_gpu::{Error, Network};

fn node(op: &str, inputs: &[&str], output: &str, attributes: Vec<(&str, AttrValue)>) -> OnnxNode {
    OnnxNode {
        name: format!("{op}_0"),
        op_type: op.into(),
        domain: String::new(),
        inputs: inputs.iter().map(|s| s.to_string()).collect(),
        outputs: vec![output.into()],
        attributes: attributes.into_iter().map(|(k, v)| (k.to_string(), v)).collect(),
    }
}

fn f32s(name: &str, dims: &[i64], v: Vec<f32>) -> OnnxTensor {
    OnnxTensor { name: name.into(), dims: dims.to_vec(), data: TensorData::F32(v) }
}

/// A one-input (`x`, 1 channel), one-output (`y`) model around `nodes` and `initializers`.
fn model(nodes: Vec<OnnxNode>, initializers: Vec<OnnxTensor>) -> Vec<u8> {
    OnnxModel {
        ir_version: 8,
        opsets: vec![(String::new(), 17)],
        producer_name: "hostile".into(),
        graph: OnnxGraph {
            name: "g".into(),
            nodes,
            initializers,
            inputs: vec![OnnxValueInfo {
                name: "x".into(),
                elem_type: 1,
                dims: vec![Some(1), Some(1), None, None],
            }],
            outputs: vec![OnnxValueInfo { name: "y".into(), elem_type: 1, dims: vec![] }],
        },
    }
    .encode()
}

/// A 3x3 conv `x -> y` (1 -> 1 channel) with extra attributes.
fn conv(attributes: Vec<(&str, AttrValue)>) -> Vec<u8> {
    model(
        vec![node("Conv", &["x", "w"], "y", attributes)],
        vec![f32s("w", &[1, 1, 3, 3], vec![0.5; 9])],
    )
}

/// Loads `bytes` and returns the error message; panics if the model loads.
fn refused(bytes: &[u8]) -> String {
    match Network::from_onnx_bytes(bytes.to_vec()) {
        Ok(net) => panic!("hostile model loaded: {net:?}"),
        Err(e) => e.to_string(),
    }
}

fn assert_mentions(msg: &str, words: &[&str]) {
    for w in words {
        assert!(msg.contains(w), "error `{msg}` does not mention `{w}`");
    }
}

/// The control: the same conv with sane attributes loads (so the refusals below are about the
/// hostile field, not the model around it).
#[test]
fn the_sane_model_loads() {
    let net = Network::from_onnx_bytes(conv(vec![("pads", AttrValue::Ints(vec![1; 4]))])).unwrap();
    assert_eq!(net.nodes.len(), 1);
}

/// A weight with dims [-1, 1, 3, 3] and no data (which once asked for usize::MAX floats): an
/// error naming the tensor and the negative dimension.
#[test]
fn negative_weight_dims() {
    let bytes = model(
        vec![node("Conv", &["x", "w"], "y", vec![])],
        vec![f32s("w", &[-1, 1, 3, 3], vec![])],
    );
    assert_mentions(&refused(&bytes), &["`w`", "negative"]);
}

/// Dims whose product exceeds the element limit (and usize: 2^40 * 2^40), with no data: refused
/// before any allocation, naming the limit.
#[test]
fn huge_weight_dims() {
    for dims in [[1i64 << 20, 1 << 20, 1, 1], [1 << 40, 1 << 40, 3, 3]] {
        let bytes =
            model(vec![node("Conv", &["x", "w"], "y", vec![])], vec![f32s("w", &dims, vec![])]);
        assert_mentions(&refused(&bytes), &["`w`", &limits::MAX_TENSOR_ELEMENTS.to_string()]);
    }
    let rank9 = model(vec![], vec![f32s("w", &[1; 9], vec![0.0])]);
    assert_mentions(&refused(&rank9), &["rank 9"]);
}

/// Dims that do not match the data (raw bytes for 9 floats, dims for 18): an error, not a
/// short tensor.
#[test]
fn dims_disagree_with_data() {
    let bytes = model(
        vec![node("Conv", &["x", "w"], "y", vec![])],
        vec![f32s("w", &[2, 1, 3, 3], vec![0.5; 9])],
    );
    assert_mentions(&refused(&bytes), &["`w`", "18 values"]);
}

/// Negative, zero and huge `kernel_shape` on Conv and MaxPool: refused naming the node.
#[test]
fn bad_kernel_shapes() {
    for ks in [vec![-3, -3], vec![1 << 40, 3], vec![0, 0]] {
        assert_mentions(
            &refused(&conv(vec![("kernel_shape", AttrValue::Ints(ks))])),
            &["Conv_0", "kernel_shape"],
        );
        let pool = model(
            vec![node(
                "MaxPool",
                &["x"],
                "y",
                vec![("kernel_shape", AttrValue::Ints(vec![-2, 1 << 40]))],
            )],
            vec![],
        );
        assert_mentions(&refused(&pool), &["MaxPool_0", "kernel_shape"]);
    }
    // A weight whose own kernel is beyond the limit.
    let k = (limits::MAX_KERNEL + 1) as i64;
    let big = model(
        vec![node("Conv", &["x", "w"], "y", vec![])],
        vec![f32s("w", &[1, 1, k, 1], vec![0.0; k as usize])],
    );
    assert_mentions(&refused(&big), &["Conv_0", "kernel"]);
}

/// Huge or negative pads, strides and dilations on Conv and MaxPool: refused naming the field.
#[test]
fn bad_pads_strides_dilations() {
    for (field, v) in [
        ("pads", vec![0, 0, 1 << 40, 1]),
        ("pads", vec![-1, 0, 0, 0]),
        ("strides", vec![1 << 33, 1]),
        ("strides", vec![0, 1]),
        ("dilations", vec![1 << 40, 1]),
        ("dilations", vec![-2, 1]),
    ] {
        assert_mentions(
            &refused(&conv(vec![(field, AttrValue::Ints(v.clone()))])),
            &["Conv_0", field],
        );
        let attrs =
            vec![("kernel_shape", AttrValue::Ints(vec![2, 2])), (field, AttrValue::Ints(v))];
        let msg = refused(&model(vec![node("MaxPool", &["x"], "y", attrs)], vec![]));
        assert_mentions(&msg, &["MaxPool_0"]);
    }
    let pad = model(
        vec![node("Pad", &["x", "p"], "y", vec![("mode", AttrValue::String(b"edge".to_vec()))])],
        vec![OnnxTensor {
            name: "p".into(),
            dims: vec![8],
            data: TensorData::I64(vec![0, 0, 1 << 50, 0, 0, 0, 0, 0]),
        }],
    );
    assert_mentions(&refused(&pad), &["Pad_0", "pads"]);
}

/// Absurd resize scales (1e30, NaN, -2, 2.5, 0.5): refused naming the node; 2 loads.
#[test]
fn bad_resize_scales() {
    let resize = |s: f32| {
        model(
            vec![node(
                "Resize",
                &["x", "", "s"],
                "y",
                vec![
                    ("mode", AttrValue::String(b"nearest".to_vec())),
                    ("coordinate_transformation_mode", AttrValue::String(b"asymmetric".to_vec())),
                    ("nearest_mode", AttrValue::String(b"floor".to_vec())),
                ],
            )],
            vec![f32s("s", &[4], vec![1.0, 1.0, s, s])],
        )
    };
    for s in [1e30, f32::NAN, -2.0, 2.5, 0.5, f32::INFINITY] {
        assert_mentions(&refused(&resize(s)), &["Resize_0", "scales"]);
    }
    assert!(Network::from_onnx_bytes(resize(2.0)).is_ok());
}

/// BatchNormalization after a conv with zero output channels (weight dims [0, 1, 3, 3]) must
/// not divide by zero: the conv is refused first; and a BN whose `var + eps` is negative is
/// refused rather than folded into NaNs.
#[test]
fn batch_norm_after_empty_conv() {
    let bn_inputs = ["c", "g", "b", "m", "v"];
    let params = |n: usize, var: f32| {
        ["g", "b", "m", "v"]
            .iter()
            .map(|p| f32s(p, &[n as i64], vec![if *p == "v" { var } else { 1.0 }; n]))
            .collect::<Vec<_>>()
    };
    let mut inits = vec![f32s("w", &[0, 1, 3, 3], vec![])];
    inits.extend(params(0, 1.0));
    let bytes = model(
        vec![
            node("Conv", &["x", "w"], "c", vec![]),
            node("BatchNormalization", &bn_inputs, "y", vec![]),
        ],
        inits,
    );
    assert_mentions(&refused(&bytes), &["Conv_0", "channels"]);
    let mut inits = vec![f32s("w", &[1, 1, 3, 3], vec![0.1; 9])];
    inits.extend(params(1, -1.0));
    let bytes = model(
        vec![
            node("Conv", &["x", "w"], "c", vec![]),
            node("BatchNormalization", &bn_inputs, "y", vec![]),
        ],
        inits,
    );
    assert_mentions(&refused(&bytes), &["BatchNormalization_0", "var"]);
}

/// A network input claiming 2^40 channels: refused naming the input and the limit.
#[test]
fn huge_input_channels() {
    let mut m = OnnxModel::parse(&conv(vec![])).unwrap();
    m.graph.inputs[0].dims[1] = Some(1 << 40);
    assert_mentions(&refused(&m.encode()), &["input `x`", &limits::MAX_CHANNELS.to_string()]);
}

/// Truncation at every byte of a small valid model, and garbage bytes: never a panic; an error
/// for every prefix that cuts into the graph (a cut after it leaves a valid, opset-less model:
/// protobuf does not frame the top level), and for the garbage (the property test
/// `onnx_fuzz.rs` does this at random on the fixtures).
#[test]
fn truncated_and_garbage() {
    let bytes = conv(vec![("pads", AttrValue::Ints(vec![1; 4]))]);
    let mut no_opset = OnnxModel::parse(&bytes).unwrap();
    no_opset.opsets.clear();
    let graph_end = no_opset.encode().len();
    assert!(graph_end < bytes.len() && bytes.starts_with(&no_opset.encode()));
    for n in 0..bytes.len() {
        let r = Network::from_onnx_bytes(bytes[..n].to_vec());
        assert!(n >= graph_end || r.is_err(), "prefix of {n} of {} bytes loaded", bytes.len());
    }
    for garbage in [
        &b"not a model at all"[..],
        &[0xff; 64],
        &[0x0a, 0xff, 0xff, 0xff, 0xff, 0x0f],
        &[0x3a, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x80, 0x01],
    ] {
        assert!(
            matches!(Network::from_onnx_bytes(garbage.to_vec()), Err(Error::Onnx(_))),
            "{garbage:?}"
        );
    }
}

/// The new operators in the forms the GPU and CPU implement load (AveragePool 2x2/2 with
/// `count_include_pad` and zero pads as PyTorch writes it, Softmax axis 1 or -3, Sigmoid, Add
/// of the input and a value, Mul of two values); every other form is refused naming the node and what is
/// unsupported: Softmax on another axis (or the default, -1) or before opset 13 (where axis 1
/// normalises over C*H*W), AveragePool with pads, ceil_mode, auto_pad SAME_*, dilations, a
/// kernel or stride above the limits, no kernel_shape; Add or Mul with a constant.
#[test]
fn new_operators_accept_only_their_supported_forms() {
    let ints = |v: &[i64]| AttrValue::Ints(v.to_vec());
    let avg = |extra: Vec<(&str, AttrValue)>| {
        let mut a = vec![("kernel_shape", ints(&[2, 2])), ("strides", ints(&[2, 2]))];
        a.extend(extra);
        model(vec![node("AveragePool", &["x"], "y", a)], vec![])
    };
    let softmax = |axis: Option<i64>| {
        model(
            vec![node(
                "Softmax",
                &["x"],
                "y",
                axis.map(|a| vec![("axis", AttrValue::Int(a))]).unwrap_or_default(),
            )],
            vec![],
        )
    };
    for ok in [
        avg(vec![
            ("pads", ints(&[0; 4])),
            ("count_include_pad", AttrValue::Int(1)),
            ("ceil_mode", AttrValue::Int(0)),
        ]),
        avg(vec![("auto_pad", AttrValue::String(b"VALID".to_vec()))]),
        softmax(Some(1)),
        softmax(Some(-3)),
        model(vec![node("Sigmoid", &["x"], "y", vec![])], vec![]),
        model(
            vec![node("Sigmoid", &["x"], "s", vec![]), node("Add", &["x", "s"], "y", vec![])],
            vec![],
        ),
        model(
            vec![node("Sigmoid", &["x"], "s", vec![]), node("Mul", &["s", "x"], "y", vec![])],
            vec![],
        ),
    ] {
        Network::from_onnx_bytes(ok).unwrap();
    }
    for (bytes, words) in [
        (softmax(Some(2)), &["Softmax_0", "axis=2", "channels"][..]),
        (softmax(None), &["Softmax_0", "axis=-1"]),
        (avg(vec![("pads", ints(&[1, 1, 1, 1]))]), &["AveragePool_0", "pads"]),
        (avg(vec![("ceil_mode", AttrValue::Int(1))]), &["AveragePool_0", "ceil_mode"]),
        (
            avg(vec![("auto_pad", AttrValue::String(b"SAME_UPPER".to_vec()))]),
            &["AveragePool_0", "auto_pad=SAME_UPPER"],
        ),
        (avg(vec![("dilations", ints(&[2, 2]))]), &["AveragePool_0", "dilated"]),
        (
            model(
                vec![node("AveragePool", &["x"], "y", vec![("kernel_shape", ints(&[64, 2]))])],
                vec![],
            ),
            &["kernel_shape", &limits::MAX_KERNEL.to_string()],
        ),
        (
            model(
                vec![node(
                    "AveragePool",
                    &["x"],
                    "y",
                    vec![("kernel_shape", ints(&[2, 2])), ("strides", ints(&[1 << 40, 2]))],
                )],
                vec![],
            ),
            &["strides", &limits::MAX_STRIDE.to_string()],
        ),
        (
            model(vec![node("AveragePool", &["x"], "y", vec![])], vec![]),
            &["kernel_shape is required"],
        ),
        (
            model(vec![node("Add", &["x", "c"], "y", vec![])], vec![f32s("c", &[1], vec![1.0])]),
            &["Add_0", "constant `c`"],
        ),
        (
            model(vec![node("Mul", &["x", "c"], "y", vec![])], vec![f32s("c", &[1], vec![2.0])]),
            &["Mul_0", "constant `c`"],
        ),
    ] {
        assert_mentions(&refused(&bytes), words);
    }
    let mut m = OnnxModel::parse(&softmax(Some(1))).unwrap();
    m.opsets = vec![(String::new(), 11)];
    assert_mentions(&refused(&m.encode()), &["Softmax_0", "opset 13"]);
}
