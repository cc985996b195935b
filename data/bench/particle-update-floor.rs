// The floor of a particle update in the benchmark fall, for data/bench/dem-timing.txt
// (fourteenth session): velocity Verlet under a constant field force for 1750 particles (one
// worker's share at N = 3500), both half kicks, the periodic wrap, the displacement since the
// list build, the kinetic energy and the largest speed; no pairs, no plate, one thread.
// Not part of the build. Run:
//   rustc --edition 2024 -C opt-level=3 -C target-cpu=native -o /tmp/floor data/bench/particle-update-floor.rs && /tmp/floor
use std::sync::atomic::{AtomicU64, Ordering::Relaxed};
use std::time::Instant;

const N: usize = 1750;

fn main() {
    let steps = 50000;
    let dt = 8.6e-8;
    let side = 2e-4;
    // plain SoA
    let mut x = vec![[0.0f64; N]; 3];
    let mut v = vec![[0.0f64; N]; 3];
    let f = vec![[0.0f64; N]; 3];
    let reference = vec![[0.0f64; N]; 3];
    let inv_m = vec![1.0e12f64; N];
    let mass = vec![1.0e-12f64; N];
    let q_per_e = vec![1.0e-19f64; N];
    for i in 0..N { x[0][i] = (i as f64 * 1.3e-7) % side; x[1][i] = 1e-4 + i as f64 * 1e-8; x[2][i] = (i as f64 * 0.7e-7) % side; }
    let e = 1e5;
    let t = Instant::now();
    let mut total_ke = 0.0;
    let mut maxmoved = 0.0f64;
    for _ in 0..steps {
        let mut ke = 0.0; let mut vmax = 0.0f64; let mut moved = 0.0f64;
        for i in 0..N {
            let q = q_per_e[i] * e;
            let fy = f[1][i] - q * e;
            let h = 0.5 * dt;
            let mut vv = [v[0][i] + h * f[0][i] * inv_m[i], v[1][i] + h * fy * inv_m[i], v[2][i] + h * f[2][i] * inv_m[i]];
            let s = vv[0]*vv[0]+vv[1]*vv[1]+vv[2]*vv[2];
            ke += 0.5 * mass[i] * s; vmax = vmax.max(s);
            vv = [vv[0] + h * f[0][i] * inv_m[i], vv[1] + h * fy * inv_m[i], vv[2] + h * f[2][i] * inv_m[i]];
            let mut nx = x[0][i] + dt * vv[0]; if nx >= side { nx -= side } else if nx < 0.0 { nx += side }
            let ny = x[1][i] + dt * vv[1];
            let mut nz = x[2][i] + dt * vv[2]; if nz >= side { nz -= side } else if nz < 0.0 { nz += side }
            let dx = nx - reference[0][i]; let dy = ny - reference[1][i]; let dz = nz - reference[2][i];
            moved = moved.max(dx*dx+dy*dy+dz*dz);
            x[0][i] = nx; x[1][i] = ny; x[2][i] = nz;
            v[0][i] = vv[0]; v[1][i] = vv[1]; v[2][i] = vv[2];
        }
        total_ke += ke + vmax; maxmoved = maxmoved.max(moved);
        std::hint::black_box(&x);
    }
    let el = t.elapsed().as_secs_f64();
    println!("plain SoA: {:.2} ns/particle-step ({total_ke:e} {maxmoved:e})", el * 1e9 / (steps * N) as f64);

    // atomics AoS 9 words
    let kin: Vec<AtomicU64> = (0..N*9).map(|k| AtomicU64::new(((k % 9) as f64 * 1e-5).to_bits())).collect();
    let t = Instant::now();
    let mut total_ke = 0.0;
    for _ in 0..steps {
        let mut ke = 0.0; let mut vmax = 0.0f64;
        for i in 0..N {
            let g = |w: usize| f64::from_bits(kin[i*9+w].load(Relaxed));
            let xx = [g(0), g(1), g(2)]; let vv0 = [g(3), g(4), g(5)];
            let q = q_per_e[i] * e;
            let fy = f[1][i] - q * e;
            let h = 0.5 * dt;
            let mut vv = [vv0[0] + h * f[0][i] * inv_m[i], vv0[1] + h * fy * inv_m[i], vv0[2] + h * f[2][i] * inv_m[i]];
            let s = vv[0]*vv[0]+vv[1]*vv[1]+vv[2]*vv[2];
            ke += 0.5 * mass[i] * s; vmax = vmax.max(s);
            vv = [vv[0] + h * f[0][i] * inv_m[i], vv[1] + h * fy * inv_m[i], vv[2] + h * f[2][i] * inv_m[i]];
            let mut nx = xx[0] + dt * vv[0]; if nx >= side { nx -= side } else if nx < 0.0 { nx += side }
            let ny = xx[1] + dt * vv[1];
            let mut nz = xx[2] + dt * vv[2]; if nz >= side { nz -= side } else if nz < 0.0 { nz += side }
            let st = |w: usize, val: f64| kin[i*9+w].store(val.to_bits(), Relaxed);
            st(0,nx); st(1,ny); st(2,nz); st(3,vv[0]); st(4,vv[1]); st(5,vv[2]);
        }
        total_ke += ke + vmax;
    }
    let el = t.elapsed().as_secs_f64();
    println!("atomic AoS: {:.2} ns/particle-step ({total_ke:e})", el * 1e9 / (steps * N) as f64);
}
