//! A trained policy as plain layers on raw observations, the form both export formats write.
//!
//! peerrl's policies act on normalised observations `(s − mean) / std`; an exported policy takes
//! the raw observation instead, so the normaliser is folded into the first layer that sees it.
//! For a layer `y = x·W + b` (W `[inputs, outputs]`) whose first `obs_dim` inputs are the
//! normalised state, the folded layer on the raw state has the rows
//! `W'_i = W_i / std_i` and the bias `b' = b − Σ_i (mean_i / std_i)·W_i`, computed in f64 and
//! rounded once, so the two differ only by the rounding of a different order of sums. The
//! other inputs of such a layer (the action columns of a critic's `[s, a]`) are left as they are.
//!
//! A policy's [`PolicyStructure`] becomes an [`ActorGraph`]: a sequence of [`Dense`] layers for
//! the deterministic and tanh-mean actors (the mean head of a tanh-Gaussian network is the first
//! `act_dim` columns of its last layer, so the log-σ columns are dropped and `tanh` follows), or
//! BEAR's best-of-samples pieces, whose scoring the ONNX graph spells out step by step.

use std::ops::Range;

use crate::algos::PolicyStructure;
use crate::data::Normalizer;
use crate::nn::{EnsembleMlp, Mlp, OutputActivation, TanhGaussianPolicy};

/// What follows an affine layer.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Activation {
    /// `max(x, 0)`.
    Relu,
    /// `tanh(x)`.
    Tanh,
    /// Nothing.
    Identity,
}

impl Activation {
    /// The name written into exported files' descriptions.
    pub fn as_str(self) -> &'static str {
        match self {
            Activation::Relu => "relu",
            Activation::Tanh => "tanh",
            Activation::Identity => "identity",
        }
    }

    /// The network's output activation, in these terms.
    fn of_output(output: OutputActivation) -> Self {
        match output {
            OutputActivation::Identity => Activation::Identity,
            OutputActivation::Tanh => Activation::Tanh,
        }
    }
}

/// One affine layer and its activation, `y = activation(x·W + b)`.
#[derive(Clone, Debug, PartialEq)]
pub struct Dense {
    /// Width of its input rows.
    pub inputs: usize,
    /// Width of its output rows.
    pub outputs: usize,
    /// `W`, `[inputs, outputs]` row-major (peerrl's layout).
    pub weight: Vec<f32>,
    /// `b`, `[outputs]`.
    pub bias: Vec<f32>,
    /// What follows the affine map.
    pub activation: Activation,
}

impl Dense {
    /// `W` in PyTorch's and ONNX `Gemm(transB = 1)`'s layout, `[outputs, inputs]` row-major.
    pub fn weight_out_in(&self) -> Vec<f32> {
        let mut transposed = vec![0.0; self.weight.len()];
        for (i, row) in self.weight.chunks_exact(self.outputs).enumerate() {
            for (o, &w) in row.iter().enumerate() {
                transposed[o * self.inputs + i] = w;
            }
        }
        transposed
    }

    /// The layer restricted to the output columns `columns`, followed by `activation`.
    fn columns(&self, columns: Range<usize>, activation: Activation) -> Dense {
        Dense {
            inputs: self.inputs,
            outputs: columns.len(),
            weight: self
                .weight
                .chunks_exact(self.outputs)
                .flat_map(|row| row[columns.clone()].iter().copied())
                .collect(),
            bias: self.bias[columns].to_vec(),
            activation,
        }
    }

    /// The same layer on raw observations where its first `normalizer.dim()` inputs were the
    /// normalised ones (see the module documentation).
    ///
    /// # Panics
    /// If the layer has fewer inputs than the normaliser has components.
    fn folded(&self, normalizer: &Normalizer) -> Dense {
        assert!(
            normalizer.dim() <= self.inputs,
            "a layer of {} inputs cannot take {} observation components",
            self.inputs,
            normalizer.dim()
        );
        let mut folded = self.clone();
        let mut bias: Vec<f64> = self.bias.iter().map(|&b| f64::from(b)).collect();
        let statistics = normalizer.mean().iter().zip(normalizer.std());
        for ((row, folded_row), (&mean, &std)) in self
            .weight
            .chunks_exact(self.outputs)
            .zip(folded.weight.chunks_exact_mut(self.outputs))
            .zip(statistics)
        {
            let (mean, std) = (f64::from(mean), f64::from(std));
            for ((&w, folded_w), b) in row.iter().zip(folded_row).zip(&mut bias) {
                let scaled = f64::from(w) / std;
                *folded_w = scaled as f32;
                *b -= mean * scaled;
            }
        }
        folded.bias = bias.iter().map(|&b| b as f32).collect();
        folded
    }
}

/// The layers of `params`, laid out as `ranges` of each layer's weight and bias say, with ReLU
/// after every hidden layer and `output` after the last.
fn dense_layers(
    layer_sizes: &[usize],
    params: &[f32],
    ranges: impl Fn(usize) -> (Range<usize>, Range<usize>),
    output: Activation,
) -> Vec<Dense> {
    let last = layer_sizes.len() - 2;
    layer_sizes
        .windows(2)
        .enumerate()
        .map(|(l, sizes)| {
            let (weight, bias) = ranges(l);
            Dense {
                inputs: sizes[0],
                outputs: sizes[1],
                weight: params[weight].to_vec(),
                bias: params[bias].to_vec(),
                activation: if l == last { output } else { Activation::Relu },
            }
        })
        .collect()
}

/// The layers of a network.
fn network_layers(net: &Mlp) -> Vec<Dense> {
    dense_layers(
        net.layer_sizes(),
        net.params(),
        |l| net.layer_param_ranges(l),
        Activation::of_output(net.output_activation()),
    )
}

/// The layers of member `member` of an ensemble (linear output).
fn member_layers(ensemble: &EnsembleMlp, member: usize) -> Vec<Dense> {
    dense_layers(
        ensemble.layer_sizes(),
        ensemble.params(),
        |l| ensemble.member_layer_param_ranges(member, l),
        Activation::Identity,
    )
}

/// Folds `normalizer` into the first of `layers`.
fn fold_first(mut layers: Vec<Dense>, normalizer: &Normalizer) -> Vec<Dense> {
    if let Some(first) = layers.first_mut() {
        *first = first.folded(normalizer);
    }
    layers
}

/// The layers of a tanh-Gaussian policy's network with its last layer cut to the mean head:
/// hidden layers with ReLU, then `(mean, log σ)` heads with no activation.
fn gaussian_heads(actor: &TanhGaussianPolicy) -> (Vec<Dense>, Dense, Dense) {
    let mut layers = network_layers(actor.network());
    let act = actor.act_dim();
    let last = layers.pop().expect("a network has at least one layer");
    let mean = last.columns(0..act, Activation::Identity);
    let log_std = last.columns(act..2 * act, Activation::Identity);
    (layers, mean, log_std)
}

/// BEAR's best-of-samples policy on raw observations (see [`PolicyStructure::BestOfSamples`]).
#[derive(Clone, Debug, PartialEq)]
pub struct BestOfSamples {
    /// The actor's hidden layers (ReLU), the normaliser folded into the first.
    pub trunk: Vec<Dense>,
    /// The mean head μ on the trunk's output (on the raw observation, folded, if the trunk is
    /// empty).
    pub mean: Dense,
    /// The log-σ head, before its clip.
    pub log_std: Dense,
    /// `(min, max)` of the log-σ clip.
    pub log_std_bounds: (f32, f32),
    /// The fixed standard-normal draws ε_j, `[samples, act_dim]`.
    pub noise: Vec<f32>,
    /// The number of draws.
    pub samples: usize,
    /// The scoring critic's layers on `[s, a]`, the normaliser folded into the state rows of
    /// the first; its output is one Q value.
    pub critic: Vec<Dense>,
}

/// A policy as layers on raw observations.
#[derive(Clone, Debug, PartialEq)]
pub enum ActorGraph {
    /// `a = layers(s)`, one after another: a multilayer perceptron, as a PyTorch
    /// `nn.Sequential` of `Linear` and activation modules computes it.
    Sequential(Vec<Dense>),
    /// BEAR's best of scored samples.
    BestOfSamples(Box<BestOfSamples>),
}

impl ActorGraph {
    /// What `structure` computes, on raw observations standardised by `normalizer` before.
    pub fn new(structure: PolicyStructure<'_>, normalizer: &Normalizer) -> Self {
        match structure {
            PolicyStructure::Network(net) => {
                ActorGraph::Sequential(fold_first(network_layers(net), normalizer))
            }
            PolicyStructure::TanhMean(actor) => {
                let (mut layers, mean, _) = gaussian_heads(actor);
                layers.push(Dense {
                    activation: Activation::Tanh,
                    ..mean
                });
                ActorGraph::Sequential(fold_first(layers, normalizer))
            }
            PolicyStructure::BestOfSamples {
                actor,
                critic,
                member,
                noise,
            } => {
                let (trunk, mut mean, mut log_std) = gaussian_heads(actor);
                if trunk.is_empty() {
                    mean = mean.folded(normalizer);
                    log_std = log_std.folded(normalizer);
                }
                ActorGraph::BestOfSamples(Box::new(BestOfSamples {
                    trunk: fold_first(trunk, normalizer),
                    mean,
                    log_std,
                    log_std_bounds: actor.log_std_bounds(),
                    noise: noise.to_vec(),
                    samples: noise.len() / actor.act_dim(),
                    critic: fold_first(member_layers(critic, member), normalizer),
                }))
            }
        }
    }

    /// Width of the observation rows it takes.
    pub fn obs_dim(&self) -> usize {
        match self {
            ActorGraph::Sequential(layers) => layers[0].inputs,
            ActorGraph::BestOfSamples(best) => best
                .trunk
                .first()
                .map_or(best.mean.inputs, |first| first.inputs),
        }
    }

    /// Width of the action rows it gives.
    pub fn act_dim(&self) -> usize {
        match self {
            ActorGraph::Sequential(layers) => layers[layers.len() - 1].outputs,
            ActorGraph::BestOfSamples(best) => best.mean.outputs,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::algos::AlgoName;
    use crate::rng::Rng;
    use crate::run::TrainConfig;
    use crate::run::config::build_algorithm;
    use rand::Rng as _;

    const OBS: usize = 5;
    const ACT: usize = 3;
    const ROWS: usize = 64;

    /// `activation(x·W + b)` for `rows` rows, in plain f64 loops: the arithmetic an exported
    /// layer stands for, independent of peerrl's engine.
    fn apply(layer: &Dense, x: &[f64], rows: usize) -> Vec<f64> {
        let mut y = vec![0.0; rows * layer.outputs];
        for r in 0..rows {
            for o in 0..layer.outputs {
                let mut sum = f64::from(layer.bias[o]);
                for i in 0..layer.inputs {
                    sum += x[r * layer.inputs + i] * f64::from(layer.weight[i * layer.outputs + o]);
                }
                y[r * layer.outputs + o] = match layer.activation {
                    Activation::Relu => sum.max(0.0),
                    Activation::Tanh => sum.tanh(),
                    Activation::Identity => sum,
                };
            }
        }
        y
    }

    fn apply_all(layers: &[Dense], x: &[f64], rows: usize) -> Vec<f64> {
        layers
            .iter()
            .fold(x.to_vec(), |h, layer| apply(layer, &h, rows))
    }

    /// The graph's actions for raw observations `obs` (`[rows, obs_dim]`).
    fn act(graph: &ActorGraph, obs: &[f32], rows: usize) -> Vec<f32> {
        let x: Vec<f64> = obs.iter().map(|&v| f64::from(v)).collect();
        let actions = match graph {
            ActorGraph::Sequential(layers) => apply_all(layers, &x, rows),
            ActorGraph::BestOfSamples(best) => {
                let h = apply_all(&best.trunk, &x, rows);
                let mean = apply(&best.mean, &h, rows);
                let log_std = apply(&best.log_std, &h, rows);
                let (min, max) = best.log_std_bounds;
                let act = best.mean.outputs;
                let mut actions = vec![0.0; rows * act];
                for r in 0..rows {
                    let mut best_q = f64::NEG_INFINITY;
                    for j in 0..best.samples {
                        let candidate: Vec<f64> = (0..act)
                            .map(|c| {
                                let std = log_std[r * act + c].clamp(min.into(), max.into()).exp();
                                let eps = f64::from(best.noise[j * act + c]);
                                (mean[r * act + c] + std * eps).tanh()
                            })
                            .collect();
                        let obs_dim = graph.obs_dim();
                        let mut input = x[r * obs_dim..(r + 1) * obs_dim].to_vec();
                        input.extend_from_slice(&candidate);
                        let q = apply_all(&best.critic, &input, 1)[0];
                        if q > best_q {
                            best_q = q;
                            actions[r * act..(r + 1) * act].copy_from_slice(&candidate);
                        }
                    }
                }
                actions
            }
        };
        actions.iter().map(|&a| a as f32).collect()
    }

    /// Observations around a mean far from 0 with spreads far from 1, as raw MuJoCo states are.
    fn raw_observations(rng: &mut Rng, normalizer: &Normalizer) -> Vec<f32> {
        (0..ROWS * OBS)
            .map(|k| {
                let c = k % OBS;
                normalizer.mean()[c] + normalizer.std()[c] * rng.random_range(-3.0..3.0)
            })
            .collect()
    }

    fn skewed_normalizer(rng: &mut Rng) -> Normalizer {
        let rows: Vec<f32> = (0..200 * OBS)
            .map(|k| {
                let c = (k % OBS) as f32;
                (c - 2.0) * 3.0 + (0.1 + c) * rng.random_range(-1.0..1.0f32)
            })
            .collect();
        Normalizer::from_observations(&rows, OBS, 1e-3)
    }

    /// Every algorithm with small networks whose actor has trained a few steps, so no weight
    /// is still at its initial draw.
    fn trained(algo: AlgoName, extra: &[&str]) -> Box<dyn crate::algos::Algorithm> {
        let mut settings = vec![
            format!("algo=\"{algo}\""),
            "seed=3".to_string(),
            "td3.hidden=[16, 8]".to_string(),
            "iql.hidden=[16, 8]".to_string(),
            "bc.hidden=[16, 8]".to_string(),
            "prdc.hidden=[16, 8]".to_string(),
            "sac_n.hidden=[16, 8]".to_string(),
            "cql.hidden=[16, 8]".to_string(),
            "bear.hidden=[16, 8]".to_string(),
        ];
        settings.extend(extra.iter().map(|s| s.to_string()));
        let config = TrainConfig::resolve(None, &settings).expect("a valid config");
        let mut algorithm = build_algorithm(&config, OBS, ACT, None, None).expect("builds");
        // Perturbs every tensor so that biases are not zero and log σ varies by state.
        let mut rng = crate::rng::seeded(11);
        let tensors = algorithm.tensors();
        let perturbed: std::collections::BTreeMap<String, Vec<f32>> = tensors
            .into_iter()
            .map(|t| {
                let values = t
                    .values
                    .iter()
                    .map(|v| v + 0.2 * rng.random_range(-1.0..1.0f32))
                    .collect();
                (t.name, values)
            })
            .collect();
        let counters: std::collections::BTreeMap<String, u64> =
            algorithm.counters().into_iter().collect();
        algorithm
            .load(&|name| perturbed.get(name).cloned(), &|name| {
                counters.get(name).copied()
            })
            .expect("restores");
        algorithm
    }

    #[test]
    fn every_algorithms_folded_graph_acts_as_its_policy_on_raw_observations() {
        let mut rng = crate::rng::seeded(5);
        let normalizer = skewed_normalizer(&mut rng);
        let cases: Vec<(AlgoName, &[&str])> = AlgoName::ALL
            .into_iter()
            .map(|a| (a, &[][..]))
            .chain([
                (AlgoName::Iql, &["iql.actor=\"deterministic\""][..]),
                (AlgoName::Bear, &["bear.eval=\"mean\""][..]),
            ])
            .collect();
        for (algo, extra) in cases {
            let algorithm = trained(algo, extra);
            let policy = algorithm.policy();
            let graph = ActorGraph::new(policy.structure(), &normalizer);
            assert_eq!((graph.obs_dim(), graph.act_dim()), (OBS, ACT), "{algo}");
            let raw = raw_observations(&mut rng, &normalizer);
            let mut normalized = raw.clone();
            normalizer.normalize_in_place(&mut normalized);
            let mut expected = vec![0.0; ROWS * ACT];
            policy.act(&normalized, ROWS, &mut expected);
            let exported = act(&graph, &raw, ROWS);
            let worst = exported
                .iter()
                .zip(&expected)
                .map(|(a, b)| (a - b).abs())
                .fold(0.0f32, f32::max);
            assert!(worst < 1e-5, "{algo} {extra:?}: differs by {worst}");
            assert!(
                expected.iter().any(|a| a.abs() > 0.1),
                "{algo}: actions all near 0, a weak check"
            );
        }
    }

    #[test]
    fn the_exported_kinds_follow_the_policys_structure() {
        let normalizer = Normalizer::identity(OBS);
        let shapes = |algo: AlgoName, extra: &[&str]| {
            let algorithm = trained(algo, extra);
            match ActorGraph::new(algorithm.policy().structure(), &normalizer) {
                ActorGraph::Sequential(layers) => layers
                    .iter()
                    .map(|l| (l.inputs, l.outputs, l.activation))
                    .collect::<Vec<_>>(),
                ActorGraph::BestOfSamples(best) => {
                    assert_eq!(best.samples, 10, "BEAR's eval_samples");
                    assert_eq!(best.critic[0].inputs, OBS + ACT);
                    vec![]
                }
            }
        };
        use Activation::{Relu, Tanh};
        let mlp = vec![(OBS, 16, Relu), (16, 8, Relu), (8, ACT, Tanh)];
        assert_eq!(shapes(AlgoName::Td3Bc, &[]), mlp);
        assert_eq!(
            shapes(AlgoName::Edac, &[]),
            mlp,
            "the log-σ columns dropped"
        );
        assert_eq!(shapes(AlgoName::Bear, &[]), vec![]);
    }

    #[test]
    fn folding_the_identity_normalizer_changes_nothing() {
        let mut rng = crate::rng::seeded(2);
        let layer = Dense {
            inputs: 2,
            outputs: 3,
            weight: (0..6).map(|_| rng.random_range(-1.0..1.0)).collect(),
            bias: vec![0.5, -0.25, 1.0],
            activation: Activation::Relu,
        };
        assert_eq!(layer.folded(&Normalizer::identity(2)), layer);
    }

    #[test]
    fn folding_scales_the_state_rows_and_leaves_the_action_rows() {
        // [s, a] with one state and one action component; mean 2, std 4.
        let normalizer = Normalizer::from_observations(&[-2.0, 6.0], 1, 0.0);
        assert_eq!(
            (normalizer.mean(), normalizer.std()),
            (&[2.0][..], &[4.0][..])
        );
        let layer = Dense {
            inputs: 2,
            outputs: 2,
            weight: vec![8.0, -4.0, 3.0, 5.0],
            bias: vec![1.0, 1.0],
            activation: Activation::Identity,
        };
        let folded = layer.folded(&normalizer);
        assert_eq!(folded.weight, vec![2.0, -1.0, 3.0, 5.0]);
        assert_eq!(folded.bias, vec![1.0 - 2.0 * 2.0, 1.0 + 2.0]);
    }

    #[test]
    fn the_torch_layout_is_the_transpose() {
        let layer = Dense {
            inputs: 2,
            outputs: 3,
            weight: vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
            bias: vec![0.0; 3],
            activation: Activation::Identity,
        };
        assert_eq!(layer.weight_out_in(), vec![1.0, 4.0, 2.0, 5.0, 3.0, 6.0]);
    }
}
