//! Reduced-model speed. Targets (issue 2): every model for one point in
//! under 1 µs; a 100,000-point sweep written as CSV in under 0.5 s.

use criterion::{Criterion, criterion_group, criterion_main};
use dustcake::cli::predict::{Grid, write_csv};
use dustcake::model::{Coefficients, ConductivityModel, Inputs, predict};
use dustcake::units::{Depth, log_space};
use std::hint::black_box;

fn one_point(c: &mut Criterion) {
    let coefficients = Coefficients::thesis();
    let inputs = Inputs {
        diameter_m: 1e-5,
        field_v_per_m: 1e6,
        depth_m: 1e-4,
        sigma_particle_s_per_m: 1e-7,
    };
    c.bench_function("predict: all models, one point", |b| {
        b.iter(|| predict(black_box(&inputs), black_box(&coefficients)))
    });
}

fn sweep_csv(c: &mut Criterion) {
    let coefficients = Coefficients::thesis();
    // 1000 diameters x 100 fields = 100,000 points over the calibrated range.
    let grid = Grid::new(
        log_space(1e-6, 1e-4, 1000),
        log_space(1e4, 1e6, 100),
        vec![Depth::Diameters(10.0)],
        vec![1e-7],
    )
    .expect("grid");
    let mut buffer = Vec::with_capacity(64 << 20);
    let mut group = c.benchmark_group("predict sweep");
    group.sample_size(10);
    group.bench_function("100,000 points as CSV, all models", |b| {
        b.iter(|| {
            buffer.clear();
            write_csv(&mut buffer, &grid, &coefficients, &ConductivityModel::ALL, true).expect("csv");
            black_box(buffer.len())
        })
    });
    group.finish();
}

criterion_group!(benches, one_point, sweep_csv);
criterion_main!(benches);
