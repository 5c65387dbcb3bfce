//! Criterion benchmarks of the simulator: one environment step, and a `VecEnv` step, with the
//! full cable model (28 nodes × 10 substeps). `cargo bench -p buoy-sim --features bench`.

use std::hint::black_box;

use buoy_sim::{Env, EnvConfig, Mode, VecEnv};
use criterion::{Criterion, Throughput, criterion_group, criterion_main};

fn actions(n: usize) -> Vec<buoy_sim::Action> {
    // A fixed pseudo-random action pattern (no RNG in the timed loop).
    (0..n)
        .map(|i| buoy_sim::Action::Discrete(((i * 7 + i / 3) % 5) as u32))
        .collect()
}

fn single_env(c: &mut Criterion) {
    let mut env = Env::new(EnvConfig::default(), Mode::Env2, 1).expect("default config is valid");
    let acts = actions(1000);
    let mut g = c.benchmark_group("env");
    g.throughput(Throughput::Elements(1));
    let mut i = 0;
    g.bench_function("step_env2", |b| {
        b.iter(|| {
            if env.t() >= 100 {
                env.reset();
            }
            i = (i + 1) % acts.len();
            black_box(env.step(acts[i]).expect("valid action"))
        })
    });
    g.finish();
}

fn vec_env(c: &mut Criterion) {
    let mut g = c.benchmark_group("vec_env");
    for n in [64usize, 1024] {
        let mut venv = VecEnv::new(EnvConfig::default(), Mode::Env2, n, 1, 1)
            .expect("default config is valid");
        let acts = actions(n);
        g.throughput(Throughput::Elements(n as u64));
        g.bench_function(format!("step_env2_n{n}_t1"), |b| {
            b.iter(|| black_box(venv.step(&acts).expect("valid actions").len()))
        });
    }
    g.finish();
}

criterion_group!(benches, single_env, vec_env);
criterion_main!(benches);
