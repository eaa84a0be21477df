//! An [`ActorGraph`] as an ONNX model (opset 17): input `obs` `[batch, obs_dim]` of raw
//! observations, output `action` `[batch, act_dim]`, the batch dimension left free.
//!
//! The few messages of `onnx.proto` a model needs are declared here with `prost`'s derive,
//! each field under its number in that file; `prost` does the wire encoding. A layer is a
//! `Gemm` (`transB = 1`, the weight `[out, in]` as PyTorch stores it, so an initializer and the
//! torch export's tensor of the same name hold the same values) and its activation; every value
//! is named after the module that computes it (`net.0`, `net.1`, …). BEAR's best-of-samples
//! policy spells out its sampling and scoring on `[batch, samples, ·]` tensors and picks the
//! candidate with `ArgMax`, which takes the first of equal maxima, as peerrl does.

use prost::Message;

use super::graph::{Activation, ActorGraph, BestOfSamples, Dense};

/// The ONNX operator set the graphs use.
pub const OPSET: i64 = 17;
/// The IR version of opset 17 (ONNX 1.12).
const IR_VERSION: i64 = 8;
/// `TensorProto.DataType.FLOAT`.
const FLOAT: i32 = 1;
/// `TensorProto.DataType.INT64`.
const INT64: i32 = 7;
/// `AttributeProto.AttributeType.INT`.
const ATTRIBUTE_INT: i32 = 2;

#[derive(Clone, PartialEq, Message)]
pub(super) struct ModelProto {
    #[prost(int64, tag = "1")]
    pub ir_version: i64,
    #[prost(message, repeated, tag = "8")]
    pub opset_import: Vec<OperatorSetIdProto>,
    #[prost(string, tag = "2")]
    pub producer_name: String,
    #[prost(string, tag = "3")]
    pub producer_version: String,
    #[prost(string, tag = "6")]
    pub doc_string: String,
    #[prost(message, optional, tag = "7")]
    pub graph: Option<GraphProto>,
    #[prost(message, repeated, tag = "14")]
    pub metadata_props: Vec<StringStringEntryProto>,
}

#[derive(Clone, PartialEq, Message)]
pub(super) struct OperatorSetIdProto {
    #[prost(string, tag = "1")]
    pub domain: String,
    #[prost(int64, tag = "2")]
    pub version: i64,
}

#[derive(Clone, PartialEq, Message)]
pub(super) struct StringStringEntryProto {
    #[prost(string, tag = "1")]
    pub key: String,
    #[prost(string, tag = "2")]
    pub value: String,
}

#[derive(Clone, PartialEq, Message)]
pub(super) struct GraphProto {
    #[prost(message, repeated, tag = "1")]
    pub node: Vec<NodeProto>,
    #[prost(string, tag = "2")]
    pub name: String,
    #[prost(message, repeated, tag = "5")]
    pub initializer: Vec<TensorProto>,
    #[prost(message, repeated, tag = "11")]
    pub input: Vec<ValueInfoProto>,
    #[prost(message, repeated, tag = "12")]
    pub output: Vec<ValueInfoProto>,
}

#[derive(Clone, PartialEq, Message)]
pub(super) struct NodeProto {
    #[prost(string, repeated, tag = "1")]
    pub input: Vec<String>,
    #[prost(string, repeated, tag = "2")]
    pub output: Vec<String>,
    #[prost(string, tag = "3")]
    pub name: String,
    #[prost(string, tag = "4")]
    pub op_type: String,
    #[prost(message, repeated, tag = "5")]
    pub attribute: Vec<AttributeProto>,
}

#[derive(Clone, PartialEq, Message)]
pub(super) struct AttributeProto {
    #[prost(string, tag = "1")]
    pub name: String,
    #[prost(int32, tag = "20")]
    pub r#type: i32,
    #[prost(int64, tag = "3")]
    pub i: i64,
}

#[derive(Clone, PartialEq, Message)]
pub(super) struct TensorProto {
    #[prost(int64, repeated, tag = "1")]
    pub dims: Vec<i64>,
    #[prost(int32, tag = "2")]
    pub data_type: i32,
    #[prost(string, tag = "8")]
    pub name: String,
    /// The values, little-endian, row-major.
    #[prost(bytes = "vec", tag = "9")]
    pub raw_data: Vec<u8>,
}

#[derive(Clone, PartialEq, Message)]
pub(super) struct ValueInfoProto {
    #[prost(string, tag = "1")]
    pub name: String,
    #[prost(message, optional, tag = "2")]
    pub r#type: Option<TypeProto>,
}

#[derive(Clone, PartialEq, Message)]
pub(super) struct TypeProto {
    #[prost(oneof = "TypeValue", tags = "1")]
    pub value: Option<TypeValue>,
}

#[derive(Clone, PartialEq, prost::Oneof)]
pub(super) enum TypeValue {
    #[prost(message, tag = "1")]
    TensorType(TensorTypeProto),
}

/// `TypeProto.Tensor`.
#[derive(Clone, PartialEq, Message)]
pub(super) struct TensorTypeProto {
    #[prost(int32, tag = "1")]
    pub elem_type: i32,
    #[prost(message, optional, tag = "2")]
    pub shape: Option<TensorShapeProto>,
}

#[derive(Clone, PartialEq, Message)]
pub(super) struct TensorShapeProto {
    #[prost(message, repeated, tag = "1")]
    pub dim: Vec<Dimension>,
}

/// `TensorShapeProto.Dimension`.
#[derive(Clone, PartialEq, Message)]
pub(super) struct Dimension {
    #[prost(oneof = "DimensionValue", tags = "1, 2")]
    pub value: Option<DimensionValue>,
}

#[derive(Clone, PartialEq, prost::Oneof)]
pub(super) enum DimensionValue {
    #[prost(int64, tag = "1")]
    DimValue(i64),
    #[prost(string, tag = "2")]
    DimParam(String),
}

/// The name of the graph's input.
pub const INPUT: &str = "obs";
/// The name of the graph's output.
pub const OUTPUT: &str = "action";
/// The name of the free batch dimension.
const BATCH: &str = "batch";

/// The model of `graph`, with `metadata` as its `metadata_props` and `doc` as its doc string,
/// encoded.
pub fn encode(graph: &ActorGraph, metadata: &[(String, String)], doc: &str) -> Vec<u8> {
    model(graph, metadata, doc).encode_to_vec()
}

/// The model of `graph` as messages.
pub(super) fn model(graph: &ActorGraph, metadata: &[(String, String)], doc: &str) -> ModelProto {
    let mut builder = GraphBuilder::default();
    match graph {
        ActorGraph::Sequential(layers) => {
            builder.layers(INPUT, layers, "net");
        }
        ActorGraph::BestOfSamples(best) => {
            builder.best_of_samples(best);
        }
    }
    let last = builder
        .nodes
        .last_mut()
        .expect("every graph computes something");
    last.output[0] = OUTPUT.to_string();
    ModelProto {
        ir_version: IR_VERSION,
        opset_import: vec![OperatorSetIdProto {
            domain: String::new(),
            version: OPSET,
        }],
        producer_name: "peerrl".to_string(),
        producer_version: env!("CARGO_PKG_VERSION").to_string(),
        doc_string: doc.to_string(),
        graph: Some(GraphProto {
            node: builder.nodes,
            name: "peerrl_policy".to_string(),
            initializer: builder.initializers,
            input: vec![batch_value(INPUT, graph.obs_dim())],
            output: vec![batch_value(OUTPUT, graph.act_dim())],
        }),
        metadata_props: metadata
            .iter()
            .map(|(key, value)| StringStringEntryProto {
                key: key.clone(),
                value: value.clone(),
            })
            .collect(),
    }
}

/// A float value `[batch, width]` with a free batch dimension.
fn batch_value(name: &str, width: usize) -> ValueInfoProto {
    ValueInfoProto {
        name: name.to_string(),
        r#type: Some(TypeProto {
            value: Some(TypeValue::TensorType(TensorTypeProto {
                elem_type: FLOAT,
                shape: Some(TensorShapeProto {
                    dim: vec![
                        Dimension {
                            value: Some(DimensionValue::DimParam(BATCH.to_string())),
                        },
                        Dimension {
                            value: Some(DimensionValue::DimValue(width as i64)),
                        },
                    ],
                }),
            })),
        }),
    }
}

fn int_attribute(name: &str, value: i64) -> AttributeProto {
    AttributeProto {
        name: name.to_string(),
        r#type: ATTRIBUTE_INT,
        i: value,
    }
}

fn dims(shape: &[usize]) -> Vec<i64> {
    shape.iter().map(|&d| d as i64).collect()
}

/// The nodes and initializers of a graph as they are added.
#[derive(Default)]
struct GraphBuilder {
    nodes: Vec<NodeProto>,
    initializers: Vec<TensorProto>,
}

impl GraphBuilder {
    /// Adds the float constant `name` of `shape`; returns its name.
    fn floats(&mut self, name: &str, shape: &[usize], values: &[f32]) -> String {
        self.initializers.push(TensorProto {
            dims: dims(shape),
            data_type: FLOAT,
            name: name.to_string(),
            raw_data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        });
        name.to_string()
    }

    /// Adds the int64 constant `name` (a shape or axes) of rank 1; returns its name.
    fn ints(&mut self, name: &str, values: &[i64]) -> String {
        self.initializers.push(TensorProto {
            dims: vec![values.len() as i64],
            data_type: INT64,
            name: name.to_string(),
            raw_data: values.iter().flat_map(|v| v.to_le_bytes()).collect(),
        });
        name.to_string()
    }

    /// Adds the node `op` computing `output` from `inputs`; returns `output`.
    fn node(
        &mut self,
        op: &str,
        inputs: &[&str],
        attributes: Vec<AttributeProto>,
        output: &str,
    ) -> String {
        self.nodes.push(NodeProto {
            input: inputs.iter().map(|s| s.to_string()).collect(),
            output: vec![output.to_string()],
            name: output.to_string(),
            op_type: op.to_string(),
            attribute: attributes,
        });
        output.to_string()
    }

    /// `layers` applied to `x` in turn, layer `l` (and its activation) numbered as the modules
    /// of `nn.Sequential` under `prefix`; returns the last value.
    fn layers(&mut self, x: &str, layers: &[Dense], prefix: &str) -> String {
        let mut value = x.to_string();
        let mut index = 0;
        for layer in layers {
            value = self.affine(&value, layer, &format!("{prefix}.{index}"));
            index += 1;
            if layer.activation != Activation::Identity {
                value = self.activation(&value, layer.activation, &format!("{prefix}.{index}"));
                index += 1;
            }
        }
        value
    }

    /// `x·W + b` as a `Gemm` named `name`, its weight `{name}.weight` `[out, in]` and bias
    /// `{name}.bias`.
    fn affine(&mut self, x: &str, layer: &Dense, name: &str) -> String {
        let weight = self.floats(
            &format!("{name}.weight"),
            &[layer.outputs, layer.inputs],
            &layer.weight_out_in(),
        );
        let bias = self.floats(&format!("{name}.bias"), &[layer.outputs], &layer.bias);
        self.node(
            "Gemm",
            &[x, &weight, &bias],
            vec![int_attribute("transB", 1)],
            name,
        )
    }

    fn activation(&mut self, x: &str, activation: Activation, name: &str) -> String {
        let op = match activation {
            Activation::Relu => "Relu",
            Activation::Tanh => "Tanh",
            Activation::Identity => "Identity",
        };
        self.node(op, &[x], vec![], name)
    }

    /// BEAR's policy: candidates `tanh(μ + σ·ε_j)` `[batch, samples, act]`, scored by the
    /// critic on `[s, a_j]` rows, the best taken per state.
    fn best_of_samples(&mut self, best: &BestOfSamples) -> String {
        let (obs, act, samples) = (
            best.critic[0].inputs - best.mean.outputs,
            best.mean.outputs,
            best.samples as i64,
        );
        let trunk = self.layers(INPUT, &best.trunk, "actor");
        let mean = self.affine(&trunk, &best.mean, "actor.mean");
        let log_std = self.affine(&trunk, &best.log_std, "actor.log_std");
        let (min, max) = best.log_std_bounds;
        let min = self.floats("actor.log_std_min", &[], &[min]);
        let max = self.floats("actor.log_std_max", &[], &[max]);
        let log_std = self.node(
            "Clip",
            &[&log_std, &min, &max],
            vec![],
            "actor.log_std_clipped",
        );
        let std = self.node("Exp", &[&log_std], vec![], "actor.std");
        let axis1 = self.ints("axis_1", &[1]);
        let mean = self.node("Unsqueeze", &[&mean, &axis1], vec![], "mean_per_sample");
        let std = self.node("Unsqueeze", &[&std, &axis1], vec![], "std_per_sample");
        let noise = self.floats("eval_noise", &[best.samples, act], &best.noise);
        let spread = self.node("Mul", &[&std, &noise], vec![], "std_times_noise");
        let pre_tanh = self.node("Add", &[&mean, &spread], vec![], "pre_tanh");
        let candidates = self.node("Tanh", &[&pre_tanh], vec![], "candidates");

        let states = self.node("Unsqueeze", &[INPUT, &axis1], vec![], "obs_per_sample");
        let repeat = self.ints("samples_shape", &[1, samples, 1]);
        let states = self.node("Expand", &[&states, &repeat], vec![], "obs_repeated");
        let pairs = self.node(
            "Concat",
            &[&states, &candidates],
            vec![int_attribute("axis", 2)],
            "state_actions",
        );
        let rows = self.ints("pair_rows_shape", &[-1, (obs + act) as i64]);
        let pairs = self.node("Reshape", &[&pairs, &rows], vec![], "state_action_rows");
        let q = self.layers(&pairs, &best.critic, "critic");
        let per_state = self.ints("q_shape", &[-1, samples]);
        let q = self.node("Reshape", &[&q, &per_state], vec![], "q_per_sample");
        let chosen = self.node(
            "ArgMax",
            &[&q],
            vec![int_attribute("axis", 1), int_attribute("keepdims", 1)],
            "best_sample",
        );
        let axis2 = self.ints("axis_2", &[2]);
        let chosen = self.node("Unsqueeze", &[&chosen, &axis2], vec![], "best_sample_3d");
        let action_shape = self.ints("action_columns_shape", &[1, 1, act as i64]);
        let chosen = self.node(
            "Expand",
            &[&chosen, &action_shape],
            vec![],
            "best_sample_per_column",
        );
        let picked = self.node(
            "GatherElements",
            &[&candidates, &chosen],
            vec![int_attribute("axis", 1)],
            "best_candidate",
        );
        let flat = self.ints("action_shape", &[-1, act as i64]);
        self.node("Reshape", &[&picked, &flat], vec![], "best_action")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn layer(inputs: usize, outputs: usize, activation: Activation) -> Dense {
        Dense {
            inputs,
            outputs,
            weight: (0..inputs * outputs).map(|k| k as f32).collect(),
            bias: (0..outputs).map(|k| -(k as f32)).collect(),
            activation,
        }
    }

    fn two_layers() -> ActorGraph {
        ActorGraph::Sequential(vec![
            layer(3, 4, Activation::Relu),
            layer(4, 2, Activation::Tanh),
        ])
    }

    #[test]
    fn a_sequential_actor_encodes_as_gemms_and_activations_named_like_torch_modules() {
        let metadata = vec![("algorithm".to_string(), "td3-bc".to_string())];
        let bytes = encode(&two_layers(), &metadata, "a policy");
        let model = ModelProto::decode(bytes.as_slice()).expect("decodes");
        assert_eq!(model.ir_version, IR_VERSION);
        assert_eq!(model.opset_import[0].version, 17);
        assert_eq!(model.opset_import[0].domain, "", "the default domain");
        assert_eq!(model.doc_string, "a policy");
        assert_eq!(model.metadata_props[0].key, "algorithm");
        let graph = model.graph.expect("a graph");
        let ops: Vec<(&str, &[String], &[String])> = graph
            .node
            .iter()
            .map(|n| (n.op_type.as_str(), &n.input[..], &n.output[..]))
            .collect();
        let strings = |v: &[&str]| v.iter().map(|s| s.to_string()).collect::<Vec<_>>();
        assert_eq!(ops.len(), 4);
        assert_eq!(ops[0].0, "Gemm");
        assert_eq!(ops[0].1, strings(&["obs", "net.0.weight", "net.0.bias"]));
        assert_eq!(
            ops[1],
            ("Relu", &strings(&["net.0"])[..], &strings(&["net.1"])[..])
        );
        assert_eq!(ops[2].1, strings(&["net.1", "net.2.weight", "net.2.bias"]));
        assert_eq!(
            ops[3],
            ("Tanh", &strings(&["net.2"])[..], &strings(&["action"])[..])
        );
        let trans_b = &graph.node[0].attribute[0];
        assert_eq!(
            (trans_b.name.as_str(), trans_b.r#type, trans_b.i),
            ("transB", 2, 1)
        );
        let weight = &graph.initializer[0];
        assert_eq!(weight.name, "net.0.weight");
        assert_eq!(weight.dims, vec![4, 3], "[out, in]");
        assert_eq!(weight.data_type, FLOAT);
        let values: Vec<f32> = weight
            .raw_data
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        // W[i, o] = 4·i + o in peerrl's [in, out]; row o of [out, in] is W[·, o].
        assert_eq!(&values[..3], &[0.0, 4.0, 8.0]);
        let shape = |v: &ValueInfoProto| match &v.r#type {
            Some(TypeProto {
                value: Some(TypeValue::TensorType(t)),
            }) => t.shape.clone().expect("a shape").dim,
            _ => panic!("not a tensor type"),
        };
        assert_eq!(graph.input[0].name, "obs");
        assert_eq!(
            shape(&graph.input[0]),
            vec![
                Dimension {
                    value: Some(DimensionValue::DimParam("batch".to_string()))
                },
                Dimension {
                    value: Some(DimensionValue::DimValue(3))
                }
            ]
        );
        assert_eq!(graph.output[0].name, "action");
        assert_eq!(
            shape(&graph.output[0])[1].value,
            Some(DimensionValue::DimValue(2))
        );
    }

    #[test]
    fn the_wire_bytes_are_protobufs_field_by_field() {
        // OperatorSetIdProto { domain: "", version: 17 }: field 2, varint → 0x10 0x11; the
        // empty domain is left out, as proto3 leaves defaults out and proto2 reads them so.
        let opset = OperatorSetIdProto {
            domain: String::new(),
            version: 17,
        };
        assert_eq!(opset.encode_to_vec(), vec![0x10, 0x11]);
        // A float dimension entry: Dimension { dim_param: "batch" } → field 2, length 5.
        let dim = Dimension {
            value: Some(DimensionValue::DimParam("batch".to_string())),
        };
        assert_eq!(dim.encode_to_vec(), [&[0x12, 5][..], b"batch"].concat());
        // ModelProto.ir_version is field 1, a varint: 0x08 then 8.
        let bytes = encode(&two_layers(), &[], "");
        assert_eq!(&bytes[..2], &[0x08, 0x08]);
    }

    #[test]
    fn bears_graph_scores_its_samples_with_the_critic_and_gathers_the_best() {
        let best = BestOfSamples {
            trunk: vec![layer(3, 4, Activation::Relu)],
            mean: layer(4, 2, Activation::Identity),
            log_std: layer(4, 2, Activation::Identity),
            log_std_bounds: (-5.0, 2.0),
            noise: vec![0.5; 6],
            samples: 3,
            critic: vec![
                layer(5, 4, Activation::Relu),
                layer(4, 1, Activation::Identity),
            ],
        };
        let model = model(&ActorGraph::BestOfSamples(Box::new(best)), &[], "");
        let graph = model.graph.expect("a graph");
        let ops: Vec<&str> = graph.node.iter().map(|n| n.op_type.as_str()).collect();
        for op in ["Clip", "Exp", "Tanh", "Concat", "ArgMax", "GatherElements"] {
            assert!(ops.contains(&op), "{op} in {ops:?}");
        }
        let last = graph.node.last().expect("nodes");
        assert_eq!(
            (last.op_type.as_str(), last.output[0].as_str()),
            ("Reshape", "action")
        );
        let noise = graph
            .initializer
            .iter()
            .find(|t| t.name == "eval_noise")
            .expect("the draws");
        assert_eq!(noise.dims, vec![3, 2]);
        let names: Vec<&str> = graph.initializer.iter().map(|t| t.name.as_str()).collect();
        for name in [
            "actor.0.weight",
            "actor.mean.weight",
            "critic.0.weight",
            "critic.2.bias",
        ] {
            assert!(names.contains(&name), "{name} in {names:?}");
        }
        assert_eq!(graph.input[0].name, "obs");
    }
}
