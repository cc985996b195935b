//! Recalibrating every relation on the shipped runs (issue 7 goal: under
//! 1 s), and the store reading that precedes it.
//!
//!   cargo bench --bench calibrate

use criterion::{Criterion, criterion_group, criterion_main};
use dustcake::calibrate::{FitOptions, calibrate};
use dustcake::model::Coefficients;
use std::hint::black_box;
use std::path::Path;

fn benches(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR")).join("data/runs");
    let (observations, _) = dustcake::cli::calibrate::observations(&root).expect("the shipped runs");
    let thesis = Coefficients::thesis();
    let mut group = c.benchmark_group("calibrate");
    group.sample_size(10);
    group.bench_function(format!("every relation, {} runs", observations.len()), |b| {
        b.iter(|| calibrate(black_box(&observations), &thesis, &FitOptions::default()))
    });
    group.bench_function("read and check the store", |b| {
        b.iter(|| dustcake::cli::calibrate::observations(black_box(&root)).expect("reads"))
    });
    group.finish();
}

criterion_group!(calibration, benches);
criterion_main!(calibration);
