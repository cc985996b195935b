//! Field-deterioration speed. Target (issue 3): one hour at one-second
//! resolution for all models and circuits in under 10 ms.

use criterion::{Criterion, criterion_group, criterion_main};
use dustcake::deposit::{Circuit, DecayOptions, Scene, simulate, simulate_all};
use dustcake::model::{Coefficients, ConductivityModel};
use std::hint::black_box;

fn decay(c: &mut Criterion) {
    let scene = Scene::default(); // Table 6.3, 60 min
    let coefficients = Coefficients::thesis();
    let options = DecayOptions::default(); // 1 s samples
    c.bench_function("decay: 1 h at 1 s, 3 models x 3 circuits", |b| {
        b.iter(|| {
            simulate_all(
                black_box(&scene),
                &coefficients,
                &ConductivityModel::ALL,
                &Circuit::ALL,
                &options,
            )
        })
    });
    for circuit in Circuit::ALL {
        c.bench_function(&format!("decay: 1 h at 1 s, empirical, {circuit}"), |b| {
            b.iter(|| {
                simulate(
                    black_box(&scene),
                    &coefficients,
                    ConductivityModel::Empirical,
                    circuit,
                    &options,
                )
            })
        });
    }
}

criterion_group!(benches, decay);
criterion_main!(benches);
