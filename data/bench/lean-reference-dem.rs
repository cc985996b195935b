// A lean single-thread DEM of the benchmark scene, for data/bench/dem-timing.txt (fifteenth
// session): how fast does the work go written plainly? Plain struct-of-arrays state, a half Verlet
// list (skin 0.1 d) from a cell grid with the tangential history carried across builds, forces
// accumulated directly per pair, the law of dustcake's lanes.rs (Hertz with Tsuji-form damping, the
// thesis's tangential law 2.5/2.6), rolling resistance as dustcake's kick, the flat plate, periodic
// x and z, the benchmark's constant drive. No I/O in the loop. Not part of the build. Measured here:
// bed 161-164 ns and fall 35-36 ns a particle-step, against dustcake's 125 and 31 at adbd1c4 (1 thread).
// Sixteenth session: the fourth argument `batched` runs the pairs' law eight touching pairs at a
// time in straight loops, as dustcake's lanes.rs does; the bed then took 128-145 ns against the
// scalar law's 166-190 ns and dustcake's 125-142 ns (1 thread, at f216dba, the same hour).
//   rustc --edition 2021 -C opt-level=3 -C target-cpu=native -o /tmp/lean data/bench/lean-reference-dem.rs
//   /tmp/lean target/dem-bench/bed_n3500.csv 5000 20           # file, steps, box side in diameters
//   /tmp/lean target/dem-bench/bed_n3500.csv 5000 20 batched   # the law eight pairs at a time
//   /tmp/lean target/dem-bench/init_n3500.csv 50000 20
use std::time::Instant;

const DT: f64 = 8.635853e-8;
const ACC: f64 = 31.875076;
const MU: f64 = 0.4;
const MU_R: f64 = 0.02;

/// Up to eight touching pairs waiting for the batched law (one slot spare for the branch-free
/// write of a pair that turns out not to touch).
#[derive(Default)]
struct Batch { len: usize, i: [u32; 9], j: [u32; 9], p: [u32; 9], d: [[f64; 9]; 3], dsq: [f64; 9], rs: [f64; 9] }

struct Sys {
    n: usize,
    side: f64,
    r: Vec<f64>, m: Vec<f64>, im: Vec<f64>, ii: Vec<f64>,
    x: [Vec<f64>; 3], v: [Vec<f64>; 3], w: [Vec<f64>; 3],
    f: [Vec<f64>; 3], t: [Vec<f64>; 3], roll: Vec<f64>,
    reference: [Vec<f64>; 3],
    // half list CSR
    off: Vec<u32>, nb: Vec<u32>, hist: Vec<[f64; 3]>,
    wall_hist: Vec<[f64; 3]>,
    skin: f64,
    // law constants
    k: f64, damp: f64, rstar: f64, mstar: f64, gstar: f64, alpha: f64, tan_ratio: f64,
    kw: f64, dampw: f64, rw: f64, mw: f64,
    builds: usize,
}

#[inline(always)]
fn periodic(d: f64, side: f64) -> f64 {
    if d > 0.5 * side { d - side } else if d < -0.5 * side { d + side } else { d }
}

impl Sys {
    fn build(&mut self) {
        self.builds += 1;
        let n = self.n;
        let rmax = self.r.iter().cloned().fold(0.0, f64::max);
        let cut = 2.0 * rmax + self.skin;
        let nc = ((self.side / cut).floor() as usize).max(1);
        let cs = self.side / nc as f64;
        let ymax = self.x[1].iter().cloned().fold(0.0, f64::max) + cut;
        let ny = ((ymax / cs).ceil() as usize).max(1) + 1;
        let cell_of = |x: f64, y: f64, z: f64| -> (usize, usize, usize) {
            let cx = ((x / cs) as isize).clamp(0, nc as isize - 1) as usize;
            let cy = ((y.max(0.0) / cs) as isize).clamp(0, ny as isize - 1) as usize;
            let cz = ((z / cs) as isize).clamp(0, nc as isize - 1) as usize;
            (cx, cy, cz)
        };
        let ncells = nc * ny * nc;
        let mut head = vec![u32::MAX; ncells];
        let mut next = vec![u32::MAX; n];
        for i in 0..n {
            let (cx, cy, cz) = cell_of(self.x[0][i], self.x[1][i], self.x[2][i]);
            let c = (cy * nc + cz) * nc + cx;
            next[i] = head[c];
            head[c] = i as u32;
        }
        let mut off = Vec::with_capacity(n + 1);
        let mut nb: Vec<u32> = Vec::with_capacity(n * 8);
        let mut hist = Vec::with_capacity(n * 8);
        off.push(0u32);
        let mut row: Vec<u32> = Vec::new();
        for i in 0..n {
            row.clear();
            let (cx, cy, cz) = cell_of(self.x[0][i], self.x[1][i], self.x[2][i]);
            for dy in -1isize..=1 {
                let yy = cy as isize + dy;
                if yy < 0 || yy >= ny as isize { continue; }
                for dz in -1isize..=1 {
                    let zz = (cz as isize + dz).rem_euclid(nc as isize) as usize;
                    for dx in -1isize..=1 {
                        let xx = (cx as isize + dx).rem_euclid(nc as isize) as usize;
                        let mut j = head[(yy as usize * nc + zz) * nc + xx];
                        while j != u32::MAX {
                            let ju = j as usize;
                            if ju > i {
                                let d0 = periodic(self.x[0][ju] - self.x[0][i], self.side);
                                let d1 = self.x[1][ju] - self.x[1][i];
                                let d2 = periodic(self.x[2][ju] - self.x[2][i], self.side);
                                let reach = self.r[i] + self.r[ju] + self.skin;
                                if d0 * d0 + d1 * d1 + d2 * d2 < reach * reach { row.push(j); }
                            }
                            j = next[ju];
                        }
                    }
                }
            }
            row.sort_unstable();
            row.dedup();
            // carry history from the old row (both sorted)
            let (a, b) = if i + 1 < self.off.len() { (self.off[i] as usize, self.off[i + 1] as usize) } else { (0, 0) };
            let mut p = a;
            for &j in &row {
                while p < b && self.nb[p] < j { p += 1; }
                let h = if p < b && self.nb[p] == j { self.hist[p] } else { [0.0; 3] };
                nb.push(j);
                hist.push(h);
            }
            off.push(nb.len() as u32);
        }
        self.off = off; self.nb = nb; self.hist = hist;
        for d in 0..3 { self.reference[d].copy_from_slice(&self.x[d]); }
    }

    #[inline(always)]
    fn law(&self, n: [f64; 3], dv: [f64; 3], s: [f64; 3], overlap: f64, h: [f64; 3],
           k: f64, damp: f64, rstar: f64, mstar: f64) -> (f64, [f64; 3], [f64; 3]) {
        let turn = [s[1] * n[2] - s[2] * n[1], s[2] * n[0] - s[0] * n[2], s[0] * n[1] - s[1] * n[0]];
        let rel = [dv[0] + turn[0], dv[1] + turn[1], dv[2] + turn[2]];
        let root = overlap.sqrt();
        let closing = rel[0] * n[0] + rel[1] * n[1] + rel[2] * n[2];
        let fnm = k * overlap * root + damp * root.sqrt() * closing;
        let slip = [rel[0] - closing * n[0], rel[1] - closing * n[1], rel[2] - closing * n[2]];
        let old_len = (h[0] * h[0] + h[1] * h[1] + h[2] * h[2]).sqrt();
        let along = h[0] * n[0] + h[1] * n[1] + h[2] * n[2];
        let mut p = [h[0] - along * n[0], h[1] - along * n[1], h[2] - along * n[2]];
        let plen = (p[0] * p[0] + p[1] * p[1] + p[2] * p[2]).sqrt();
        if plen > 0.0 { let sc = old_len / plen; p = [p[0] * sc, p[1] * sc, p[2] * sc]; }
        let mut xi = [p[0] + slip[0] * DT, p[1] + slip[1] * DT, p[2] + slip[2] * DT];
        let xi_max = MU * self.tan_ratio * overlap;
        let len = (xi[0] * xi[0] + xi[1] * xi[1] + xi[2] * xi[2]).sqrt();
        if len > xi_max { let c = xi_max / len; xi = [xi[0] * c, xi[1] * c, xi[2] * c]; }
        let length = len.min(xi_max).max(f64::MIN_POSITIVE);
        let limit = MU * fnm.abs();
        let rem = 1.0 - length / xi_max;
        let mag = limit * (1.0 - rem * rem.sqrt());
        let factor = -mag / length;
        let ks = 8.0 * self.gstar * (rstar * overlap).sqrt();
        let dash = self.alpha * (2.0 / 3.0 * ks * mstar).sqrt();
        let mut t = [xi[0] * factor - dash * slip[0], xi[1] * factor - dash * slip[1], xi[2] * factor - dash * slip[2]];
        let tot = (t[0] * t[0] + t[1] * t[1] + t[2] * t[2]).sqrt();
        if tot > limit && tot > 0.0 { let c = limit / tot; t = [t[0] * c, t[1] * c, t[2] * c]; }
        (fnm, t, xi)
    }

    fn clear_forces(&mut self) {
        for d in 0..3 { self.f[d].fill(0.0); self.t[d].fill(0.0); }
        self.roll.fill(0.0);
    }

    /// A touching pair's force, torques and rolling load, added to both spheres.
    #[inline(always)]
    fn add_pair(&mut self, i: usize, j: usize, nrm: [f64; 3], fnm: f64, tan: [f64; 3]) {
        let (ri, rj) = (self.r[i], self.r[j]);
        let fi = [-nrm[0] * fnm + tan[0], -nrm[1] * fnm + tan[1], -nrm[2] * fnm + tan[2]];
        let tw = [nrm[1] * tan[2] - nrm[2] * tan[1], nrm[2] * tan[0] - nrm[0] * tan[2], nrm[0] * tan[1] - nrm[1] * tan[0]];
        for c in 0..3 {
            self.f[c][i] += fi[c];
            self.f[c][j] -= fi[c];
            self.t[c][i] += ri * tw[c];
            self.t[c][j] += rj * tw[c];
        }
        let rl = MU_R * fnm.abs();
        self.roll[i] += ri * rl;
        self.roll[j] += rj * rl;
    }

    fn forces(&mut self) -> (f64, usize) {
        let n = self.n;
        self.clear_forces();
        let mut worst = 0.0f64;
        let mut touching = 0usize;
        let side = self.side;
        for i in 0..n {
            let (xi0, xi1, xi2, ri) = (self.x[0][i], self.x[1][i], self.x[2][i], self.r[i]);
            let (a, b) = (self.off[i] as usize, self.off[i + 1] as usize);
            for p in a..b {
                let j = self.nb[p] as usize;
                let d = [periodic(self.x[0][j] - xi0, side), self.x[1][j] - xi1, periodic(self.x[2][j] - xi2, side)];
                let dsq = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                let rs = ri + self.r[j];
                if dsq >= rs * rs { self.hist[p] = [0.0; 3]; continue; }
                touching += 1;
                let dist = dsq.sqrt();
                let overlap = rs - dist;
                let inv = 1.0 / dist;
                let nrm = [d[0] * inv, d[1] * inv, d[2] * inv];
                let dv = [self.v[0][i] - self.v[0][j], self.v[1][i] - self.v[1][j], self.v[2][i] - self.v[2][j]];
                let rj = self.r[j];
                let s = [ri * self.w[0][i] + rj * self.w[0][j], ri * self.w[1][i] + rj * self.w[1][j], ri * self.w[2][i] + rj * self.w[2][j]];
                let (fnm, tan, xi) = self.law(nrm, dv, s, overlap, self.hist[p], self.k, self.damp, self.rstar, self.mstar);
                self.hist[p] = xi;
                worst = worst.max(overlap / ri.min(rj));
                self.add_pair(i, j, nrm, fnm, tan);
            }
        }
        worst = worst.max(self.plate_and_field());
        (worst, touching)
    }

    /// The plate's contacts and the drive, for both force loops; the largest plate overlap ratio.
    fn plate_and_field(&mut self) -> f64 {
        let mut worst = 0.0f64;
        for i in 0..self.n {
            let r = self.r[i];
            let gap = self.x[1][i] - r;
            if gap < 0.0 {
                let overlap = -gap;
                let nrm = [0.0, -1.0, 0.0];
                let dv = [self.v[0][i], self.v[1][i], self.v[2][i]];
                let s = [r * self.w[0][i], r * self.w[1][i], r * self.w[2][i]];
                let (fnm, tan, xi) = self.law(nrm, dv, s, overlap, self.wall_hist[i], self.kw, self.dampw, self.rw, self.mw);
                self.wall_hist[i] = xi;
                self.f[1][i] += fnm;
                for c in 0..3 { self.f[c][i] += tan[c]; }
                let tw = [nrm[1] * tan[2] - nrm[2] * tan[1], nrm[2] * tan[0] - nrm[0] * tan[2], nrm[0] * tan[1] - nrm[1] * tan[0]];
                for c in 0..3 { self.t[c][i] += r * tw[c]; }
                self.roll[i] += MU_R * r * fnm.abs();
                worst = worst.max(overlap / r);
            } else {
                self.wall_hist[i] = [0.0; 3];
            }
            self.f[1][i] -= ACC * self.m[i];
        }
        worst
    }

    /// The same forces with the touching pairs gathered eight at a time and the law run
    /// across them in straight loops (as dustcake's lanes.rs does), then added back.
    fn forces_batched(&mut self) -> (f64, usize) {
        let n = self.n;
        self.clear_forces();
        let mut worst = 0.0f64;
        let mut touching = 0usize;
        let side = self.side;
        let mut b = Batch::default();
        for i in 0..n {
            let (xi0, xi1, xi2, ri) = (self.x[0][i], self.x[1][i], self.x[2][i], self.r[i]);
            let (a, e) = (self.off[i] as usize, self.off[i + 1] as usize);
            for p in a..e {
                let j = self.nb[p] as usize;
                let d = [periodic(self.x[0][j] - xi0, side), self.x[1][j] - xi1, periodic(self.x[2][j] - xi2, side)];
                let dsq = d[0] * d[0] + d[1] * d[1] + d[2] * d[2];
                let rs = ri + self.r[j];
                let t = dsq < rs * rs;
                let h = self.hist[p];
                self.hist[p] = if t { h } else { [0.0; 3] };
                let l = b.len;
                b.i[l] = i as u32; b.j[l] = j as u32; b.p[l] = p as u32;
                b.d[0][l] = d[0]; b.d[1][l] = d[1]; b.d[2][l] = d[2];
                b.dsq[l] = dsq; b.rs[l] = rs;
                b.len += t as usize;
                if b.len == 8 {
                    touching += 8;
                    worst = worst.max(self.drain(&mut b));
                }
            }
        }
        touching += b.len;
        worst = worst.max(self.drain(&mut b));
        worst = worst.max(self.plate_and_field());
        (worst, touching)
    }

    #[inline(never)]
    fn drain(&mut self, b: &mut Batch) -> f64 {
        let m = b.len;
        if m == 0 { return 0.0; }
        const L: usize = 8;
        let mut nrm = [[0.0f64; L]; 3];
        let mut dv = [[0.0f64; L]; 3];
        let mut s = [[0.0f64; L]; 3];
        let mut h = [[0.0f64; L]; 3];
        let mut overlap = [0.0f64; L];
        let mut ratio = [0.0f64; L];
        for l in 0..m {
            let (i, j, p) = (b.i[l] as usize, b.j[l] as usize, b.p[l] as usize);
            let (ri, rj) = (self.r[i], self.r[j]);
            let hp = self.hist[p];
            for c in 0..3 {
                dv[c][l] = self.v[c][i] - self.v[c][j];
                s[c][l] = ri * self.w[c][i] + rj * self.w[c][j];
                h[c][l] = hp[c];
            }
            ratio[l] = 1.0 / ri.min(rj);
        }
        for l in 0..L {
            let dist = b.dsq[l].sqrt();
            let inv = 1.0 / dist;
            overlap[l] = b.rs[l] - dist;
            for c in 0..3 { nrm[c][l] = b.d[c][l] * inv; }
        }
        if m < L { for l in m..L { overlap[l] = 1e-12; for c in 0..3 { nrm[c][l] = if c == 0 {1.0} else {0.0}; dv[c][l]=0.0; s[c][l]=0.0; h[c][l]=0.0; } } }
        let mut fnm = [0.0f64; L];
        let mut tan = [[0.0f64; L]; 3];
        let mut xi = [[0.0f64; L]; 3];
        for l in 0..L {
            let n = [nrm[0][l], nrm[1][l], nrm[2][l]];
            let dvl = [dv[0][l], dv[1][l], dv[2][l]];
            let sl = [s[0][l], s[1][l], s[2][l]];
            let hl = [h[0][l], h[1][l], h[2][l]];
            let (f, t, x) = self.law(n, dvl, sl, overlap[l], hl, self.k, self.damp, self.rstar, self.mstar);
            fnm[l] = f;
            for c in 0..3 { tan[c][l] = t[c]; xi[c][l] = x[c]; }
        }
        let mut worst = 0.0f64;
        for l in 0..m {
            let (i, j, p) = (b.i[l] as usize, b.j[l] as usize, b.p[l] as usize);
            self.hist[p] = [xi[0][l], xi[1][l], xi[2][l]];
            worst = worst.max(overlap[l] * ratio[l]);
            self.add_pair(i, j, [nrm[0][l], nrm[1][l], nrm[2][l]], fnm[l], [tan[0][l], tan[1][l], tan[2][l]]);
        }
        b.len = 0;
        worst
    }

    fn kick(&mut self) -> (f64, f64) {
        let half = 0.5 * DT;
        let mut ke = 0.0; let mut vmax = 0.0f64;
        for i in 0..self.n {
            for c in 0..3 {
                self.v[c][i] += half * self.f[c][i] * self.im[i];
                self.w[c][i] += half * self.t[c][i] * self.ii[i];
            }
            let rolling = self.roll[i];
            if rolling > 0.0 {
                let w = [self.w[0][i], self.w[1][i], self.w[2][i]];
                let spin = (w[0] * w[0] + w[1] * w[1] + w[2] * w[2]).sqrt();
                let slow = half * rolling * self.ii[i];
                let sc = if spin <= slow { 0.0 } else { (spin - slow) / spin };
                for c in 0..3 { self.w[c][i] = w[c] * sc; }
            }
            let s = self.v[0][i] * self.v[0][i] + self.v[1][i] * self.v[1][i] + self.v[2][i] * self.v[2][i];
            let ws = self.w[0][i] * self.w[0][i] + self.w[1][i] * self.w[1][i] + self.w[2][i] * self.w[2][i];
            ke += 0.5 * self.m[i] * s + 0.5 * ws / self.ii[i];
            vmax = vmax.max(s);
        }
        (ke, vmax.sqrt())
    }

    fn drift(&mut self) -> f64 {
        let side = self.side;
        let mut moved = 0.0f64;
        for i in 0..self.n {
            let mut x0 = self.x[0][i] + DT * self.v[0][i];
            if x0 >= side { x0 -= side } else if x0 < 0.0 { x0 += side }
            let x1 = self.x[1][i] + DT * self.v[1][i];
            let mut x2 = self.x[2][i] + DT * self.v[2][i];
            if x2 >= side { x2 -= side } else if x2 < 0.0 { x2 += side }
            self.x[0][i] = x0; self.x[1][i] = x1; self.x[2][i] = x2;
            let d0 = periodic(x0 - self.reference[0][i], side);
            let d1 = x1 - self.reference[1][i];
            let d2 = periodic(x2 - self.reference[2][i], side);
            moved = moved.max(d0 * d0 + d1 * d1 + d2 * d2);
        }
        moved
    }
}

fn main() {
    let args: Vec<String> = std::env::args().collect();
    let path = &args[1];
    let steps: usize = args[2].parse().unwrap();
    let side_d: f64 = args[3].parse().unwrap();
    let batched = match args.get(4).map(String::as_str) {
        None | Some("scalar") => false,
        Some("batched") => true,
        Some(other) => panic!("the fourth argument is scalar or batched, not {other}"),
    };
    let text = std::fs::read_to_string(path).unwrap();
    let mut pos = Vec::new(); let mut rad = Vec::new();
    for line in text.lines().skip(1) {
        let v: Vec<f64> = line.split(',').map(|s| s.parse().unwrap()).collect();
        pos.push([v[0], v[1], v[2]]); rad.push(v[3]);
    }
    let n = pos.len();
    let d = 2.0 * rad[0];
    let rho = 2500.0; let y = 1e7; let nu: f64 = 0.29;
    let estar = y / (2.0 * (1.0 - nu * nu));
    let g = y / (2.0 * (1.0 + nu));
    let gstar = g / (2.0 * (2.0 - nu));
    let m0 = rho * 4.0 / 3.0 * std::f64::consts::PI * rad[0].powi(3);
    let rstar = rad[0] / 2.0; let mstar = m0 / 2.0;
    let alpha = 1.0;
    let k = 4.0 / 3.0 * estar * rstar.sqrt();
    let kw = 4.0 / 3.0 * estar * rad[0].sqrt();
    let z = || vec![0.0; n];
    let mut s = Sys {
        n, side: side_d * d,
        r: rad.clone(),
        m: rad.iter().map(|r| rho * 4.0 / 3.0 * std::f64::consts::PI * r.powi(3)).collect(),
        im: vec![0.0; n], ii: vec![0.0; n],
        x: [pos.iter().map(|p| p[0]).collect(), pos.iter().map(|p| p[1]).collect(), pos.iter().map(|p| p[2]).collect()],
        v: [z(), z(), z()], w: [z(), z(), z()], f: [z(), z(), z()], t: [z(), z(), z()], roll: z(),
        reference: [z(), z(), z()],
        off: vec![], nb: vec![], hist: vec![], wall_hist: vec![[0.0; 3]; n],
        skin: 0.1 * d,
        k, damp: alpha * (mstar * k).sqrt(), rstar, mstar, gstar, alpha, tan_ratio: (2.0 - nu) / (2.0 * (1.0 - nu)),
        kw, dampw: alpha * (m0 * kw).sqrt(), rw: rad[0], mw: m0,
        builds: 0,
    };
    for i in 0..n { s.im[i] = 1.0 / s.m[i]; s.ii[i] = 1.0 / (0.4 * s.m[i] * s.r[i] * s.r[i]); }
    s.build();
    s.forces();
    let t0 = Instant::now();
    let mut ke = 0.0; let mut vmax = 0.0; let mut touching = 0; let mut worst = 0.0;
    for _ in 0..steps {
        s.kick();
        let moved = s.drift();
        if moved > 0.25 * s.skin * s.skin { s.build(); }
        let (w, t) = if batched { s.forces_batched() } else { s.forces() };
        worst = w; touching = t;
        let (k2, v2) = s.kick();
        ke = k2; vmax = v2;
    }
    let el = t0.elapsed().as_secs_f64();
    let listed = s.nb.len();
    println!("N {n} steps {steps} wall {el:.3} s  {:.3e} particle-steps/s  {:.1} ns/p-step  builds {}  listed/p {:.2} touching/p {:.2}  ke {ke:.3e} vmax {vmax:.3e} worst {worst:.3}",
        (n * steps) as f64 / el, el * 1e9 / (n * steps) as f64, s.builds, listed as f64 / n as f64, touching as f64 / n as f64);
}
