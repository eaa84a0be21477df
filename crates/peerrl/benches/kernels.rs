//! Criterion benchmarks of the engine's kernels at the paper's sizes: a critic's forward and
//! backward pass, a 10-member ensemble's forward pass, PIC's candidate evaluation, and the peer
//! index build. Throughput is reported in floating-point operations (2 per multiply-add of the
//! matmuls; bias, activation and the rest uncounted), so criterion's "elem/s" reads as FLOP/s.
//! The network kernels run twice, in a pool of one thread and in one of two (ids ending in
//! `1 thread` / `2 threads`): one core's rate and the two cores' rate, the yardstick of the
//! profile `peerrl bench --profile` prints.
//!
//! `cargo bench -p peerrl --bench kernels`

use criterion::{BenchmarkId, Criterion, Throughput, criterion_group, criterion_main};
use peerrl::experiments::bench::{SyntheticStates, synthetic_dataset};
use peerrl::nn::{EnsembleMlp, Mlp, OutputActivation};
use peerrl::peers::{PeerConfig, PeerIndex};

const OBS: usize = 17;
const ACT: usize = 6;
const HIDDEN: usize = 256;
const BATCH: usize = 256;

/// Multiply-add FLOPs of one forward pass of `sizes` over `rows` rows.
fn forward_flops(sizes: &[usize], rows: usize) -> u64 {
    sizes
        .windows(2)
        .map(|w| 2 * (rows * w[0] * w[1]) as u64)
        .sum()
}

fn inputs(rows: usize, width: usize) -> Vec<f32> {
    (0..rows * width)
        .map(|i| ((i * 7919) % 1000) as f32 / 1000.0 - 0.5)
        .collect()
}

/// A pool of one thread and one of two, with the suffix their benchmark ids carry.
fn pools() -> [(rayon::ThreadPool, &'static str); 2] {
    [(1, "1 thread"), (2, "2 threads")].map(|(threads, name)| {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .expect("thread pool");
        (pool, name)
    })
}

fn critic(c: &mut Criterion) {
    let sizes = [OBS + ACT, HIDDEN, HIDDEN, 1];
    let mut rng = peerrl::rng::seeded(0);
    let net = Mlp::new(&sizes, OutputActivation::Identity, &mut rng).expect("builds");
    let mut group = c.benchmark_group("critic 23-256-256-1");
    for (pool, threads) in pools() {
        // PIC-TD3 evaluates both critics on every candidate of the batch: 256 × 11 rows.
        for rows in [BATCH, BATCH * 11] {
            let x = inputs(rows, OBS + ACT);
            let mut ws = net.workspace(rows);
            group.throughput(Throughput::Elements(forward_flops(&sizes, rows)));
            group.bench_function(BenchmarkId::new(format!("forward, {threads}"), rows), |b| {
                pool.install(|| b.iter(|| net.forward(&x, rows, &mut ws)[0]));
            });
        }
        let x = inputs(BATCH, OBS + ACT);
        let mut ws = net.workspace(BATCH);
        let d_out = vec![1.0 / BATCH as f32; BATCH];
        let mut grads = vec![0.0; net.num_params()];
        // Backward: the weight gradient and the input gradient, two matmuls per layer.
        group.throughput(Throughput::Elements(3 * forward_flops(&sizes, BATCH)));
        group.bench_function(format!("forward + backward, 256 rows, {threads}"), |b| {
            pool.install(|| {
                b.iter(|| {
                    net.forward(&x, BATCH, &mut ws);
                    net.backward(&mut ws, &d_out, &mut grads, None);
                    grads[0]
                });
            });
        });
    }
    group.finish();
}

fn ensemble(c: &mut Criterion) {
    let members = 10;
    let sizes = [OBS + ACT, HIDDEN, HIDDEN, HIDDEN, 1];
    let mut rng = peerrl::rng::seeded(0);
    let net = EnsembleMlp::new(members, &sizes, &mut rng).expect("builds");
    let x = inputs(BATCH, OBS + ACT);
    let mut ws = net.workspace(BATCH);
    let mut group = c.benchmark_group("ensemble of 10, 23-256-256-256-1");
    group.throughput(Throughput::Elements(
        members as u64 * forward_flops(&sizes, BATCH),
    ));
    for (pool, threads) in pools() {
        group.bench_function(format!("forward, 256 rows, {threads}"), |b| {
            pool.install(|| b.iter(|| net.forward(&x, BATCH, &mut ws)[0]));
        });
    }
    group.finish();
}

fn peer_index(c: &mut Criterion) {
    let rows = 100_000;
    let dataset =
        synthetic_dataset(rows, OBS, ACT, SyntheticStates::Trajectories, 0).expect("data");
    let config = PeerConfig::default();
    let mut group = c.benchmark_group("peer index");
    group.sample_size(10);
    group.throughput(Throughput::Elements(rows as u64));
    group.bench_function("build, 100k trajectory states, K = 10", |b| {
        b.iter(|| {
            PeerIndex::build(
                dataset.observations(),
                OBS,
                dataset.actions(),
                ACT,
                &config,
                &|_| {},
            )
            .expect("builds")
            .len()
        });
    });
    group.finish();
}

criterion_group!(kernels, critic, ensemble, peer_index);
criterion_main!(kernels);
