//! An [`ActorGraph::Sequential`] as a safetensors file that PyTorch's `nn.Sequential` loads.
//!
//! Layer `l` of the graph is module `net.{i}`, an `nn.Linear` whose `weight` is `[out, in]`
//! (PyTorch's layout, the transpose of peerrl's) and `bias` `[out]`; its activation, unless
//! it is none, is the next module (`nn.ReLU`, `nn.Tanh`), which holds no tensor. So a graph of
//! three layers is `net.0`, `net.2` and `net.4`, the tensor names of the `Actor.net` of CORL's
//! TD3+BC. The file's metadata describes the `Sequential` (its layer sizes, activations and the
//! action scale) so that it can be rebuilt without this documentation.

use std::collections::HashMap;

use safetensors::tensor::{Dtype, SafeTensorError, TensorView};

use super::graph::{Activation, Dense};

/// `nn.Sequential(...)` of `layers` as PyTorch prints it, e.g.
/// `Sequential(Linear(11, 256), ReLU(), Linear(256, 3), Tanh())`.
pub fn sequential_description(layers: &[Dense]) -> String {
    let modules: Vec<String> = layers
        .iter()
        .flat_map(|layer| {
            let linear = format!("Linear({}, {})", layer.inputs, layer.outputs);
            let activation = match layer.activation {
                Activation::Relu => Some("ReLU()".to_string()),
                Activation::Tanh => Some("Tanh()".to_string()),
                Activation::Identity => None,
            };
            std::iter::once(linear).chain(activation)
        })
        .collect();
    format!("Sequential({})", modules.join(", "))
}

/// `(name, shape, values)` of every tensor of `layers`, in module order.
pub fn named_tensors(layers: &[Dense]) -> Vec<(String, Vec<usize>, Vec<f32>)> {
    let mut tensors = Vec::with_capacity(2 * layers.len());
    let mut index = 0;
    for layer in layers {
        tensors.push((
            format!("net.{index}.weight"),
            vec![layer.outputs, layer.inputs],
            layer.weight_out_in(),
        ));
        tensors.push((
            format!("net.{index}.bias"),
            vec![layer.outputs],
            layer.bias.clone(),
        ));
        index += if layer.activation == Activation::Identity {
            1
        } else {
            2
        };
    }
    tensors
}

/// The metadata entries that describe the `Sequential` of `layers`: `sequential`,
/// `layer_sizes` (`[in, hidden.., out]`, JSON), `activations` (one per layer, JSON) and
/// `format = "pt"`, which PyTorch tools look for.
pub fn sequential_metadata(layers: &[Dense]) -> Vec<(String, String)> {
    let sizes: Vec<usize> = std::iter::once(layers[0].inputs)
        .chain(layers.iter().map(|l| l.outputs))
        .collect();
    let activations: Vec<&str> = layers.iter().map(|l| l.activation.as_str()).collect();
    vec![
        ("format".to_string(), "pt".to_string()),
        ("sequential".to_string(), sequential_description(layers)),
        (
            "layer_sizes".to_string(),
            serde_json::to_string(&sizes).expect("sizes serialise"),
        ),
        (
            "activations".to_string(),
            serde_json::to_string(&activations).expect("names serialise"),
        ),
    ]
}

/// The safetensors file of `layers` (f32, little-endian), with `metadata` in its header.
pub fn encode(layers: &[Dense], metadata: &[(String, String)]) -> Result<Vec<u8>, SafeTensorError> {
    let tensors = named_tensors(layers);
    let bytes: Vec<Vec<u8>> = tensors
        .iter()
        .map(|(_, _, values)| values.iter().flat_map(|v| v.to_le_bytes()).collect())
        .collect();
    let views = tensors
        .iter()
        .zip(&bytes)
        .map(|((name, shape, _), raw)| {
            TensorView::new(Dtype::F32, shape.clone(), raw).map(|view| (name.clone(), view))
        })
        .collect::<Result<Vec<_>, _>>()?;
    let metadata: HashMap<String, String> = metadata.iter().cloned().collect();
    safetensors::tensor::serialize(views, Some(metadata))
}

#[cfg(test)]
mod tests {
    use super::*;
    use safetensors::SafeTensors;

    fn layer(inputs: usize, outputs: usize, activation: Activation) -> Dense {
        Dense {
            inputs,
            outputs,
            weight: (0..inputs * outputs).map(|k| k as f32).collect(),
            bias: (0..outputs).map(|k| k as f32 + 0.5).collect(),
            activation,
        }
    }

    fn actor() -> Vec<Dense> {
        vec![
            layer(3, 4, Activation::Relu),
            layer(4, 4, Activation::Relu),
            layer(4, 2, Activation::Tanh),
        ]
    }

    #[test]
    fn tensors_are_named_and_shaped_as_the_modules_of_a_sequential() {
        let names: Vec<(String, Vec<usize>)> = named_tensors(&actor())
            .into_iter()
            .map(|(name, shape, _)| (name, shape))
            .collect();
        let expected = [
            ("net.0.weight", vec![4, 3]),
            ("net.0.bias", vec![4]),
            ("net.2.weight", vec![4, 4]),
            ("net.2.bias", vec![4]),
            ("net.4.weight", vec![2, 4]),
            ("net.4.bias", vec![2]),
        ]
        .map(|(n, s)| (n.to_string(), s));
        assert_eq!(names, expected);
        assert_eq!(
            sequential_description(&actor()),
            "Sequential(Linear(3, 4), ReLU(), Linear(4, 4), ReLU(), Linear(4, 2), Tanh())"
        );
    }

    #[test]
    fn a_layer_without_activation_takes_one_module_index() {
        let layers = vec![
            layer(3, 4, Activation::Identity),
            layer(4, 2, Activation::Tanh),
        ];
        let names: Vec<String> = named_tensors(&layers).into_iter().map(|t| t.0).collect();
        assert_eq!(names[2], "net.1.weight");
        assert_eq!(
            sequential_description(&layers),
            "Sequential(Linear(3, 4), Linear(4, 2), Tanh())"
        );
    }

    #[test]
    fn the_file_reads_back_with_its_values_and_metadata() {
        let mut metadata = sequential_metadata(&actor());
        metadata.push(("algorithm".to_string(), "td3-bc".to_string()));
        let bytes = encode(&actor(), &metadata).expect("encodes");
        let file = SafeTensors::deserialize(&bytes).expect("a safetensors file");
        let weight = file.tensor("net.4.weight").expect("the last layer");
        assert_eq!(weight.shape(), &[2, 4]);
        assert_eq!(weight.dtype(), Dtype::F32);
        let values: Vec<f32> = weight
            .data()
            .chunks_exact(4)
            .map(|b| f32::from_le_bytes([b[0], b[1], b[2], b[3]]))
            .collect();
        // Row o of [out, in] is column o of peerrl's W[i, o] = 2·i + o.
        assert_eq!(values, vec![0.0, 2.0, 4.0, 6.0, 1.0, 3.0, 5.0, 7.0]);
        let (_, header) = SafeTensors::read_metadata(&bytes).expect("a header");
        let stored = header.metadata().clone().expect("metadata");
        assert_eq!(stored["format"], "pt");
        assert_eq!(stored["layer_sizes"], "[3,4,4,2]");
        assert_eq!(stored["activations"], r#"["relu","relu","tanh"]"#);
        assert_eq!(stored["algorithm"], "td3-bc");
    }
}
