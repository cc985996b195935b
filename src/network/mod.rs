//! Nodal analysis of a packing's effective conductivity (thesis Chapter 5,
//! Eqs. 5.9-5.13 and Appendix I; physics.md section 4). Pure: a network in,
//! potentials and currents out.
//!
//! Particles are nodes and contacts are edges (across the periodic sides
//! too). Kirchhoff's law `A^T g A u = 0` holds at every free node; the
//! bottom electrode (particles touching the plate) is at 0 V and the top
//! electrode (particles cut by the plane at 90 % of the packing height) at
//! dV, particles above that plane being left out as the thesis leaves out
//! the top 10 %. Then `sigma_eff = I H / (S dV)`, with I the current into the
//! top electrode, S the plate area, and H the distance between the mean
//! centre heights of the top and bottom electrode particles, so that a
//! simple cubic lattice gives `sigma_m d_c / s` exactly.
//!
//! Nodes not joined to both electrodes carry no current and make the system
//! singular: they are removed and counted. Dangling trees (free nodes of
//! degree one, stripped repeatedly) carry none either; they are removed and
//! counted separately. Three solvers share [`Solver`]: Gauss-Seidel as in
//! the thesis, conjugate gradients with a Jacobi preconditioner, and a
//! sparse Cholesky factorisation (faer, AMD ordering). Before the last two,
//! chains of free nodes with exactly two contacts are replaced by their
//! series resistance and their potentials recovered afterwards (exact; a
//! loose packing is mostly such chains: loose-1e5 by CG 1.06 s to 0.41 s).

use std::time::Instant;

use rayon::prelude::*;

use crate::analysis::Packing;

/// Why a network cannot be solved.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[non_exhaustive]
pub enum NetworkError {
    /// A conductance that is zero, negative or not a number.
    #[error("edge {edge} between nodes {i} and {j} has conductance {conductance} S; it must be positive and finite")]
    BadConductance {
        /// Edge index.
        edge: usize,
        /// First node.
        i: usize,
        /// Second node.
        j: usize,
        /// The value.
        conductance: f64,
    },
    /// An edge or electrode naming a node that does not exist.
    #[error("node {node} is named, but the network has only {nodes} nodes")]
    BadNode {
        /// The node.
        node: usize,
        /// Node count.
        nodes: usize,
    },
    /// The direct factorisation failed.
    #[error("the sparse Cholesky factorisation failed: {0}")]
    Factorisation(String),
    /// Geometry that gives no conducting depth or area.
    #[error("{0}")]
    Geometry(String),
}

/// A resistor network with fixed potentials.
#[derive(Debug, Clone, PartialEq)]
pub struct Network {
    /// Number of nodes.
    pub nodes: usize,
    /// Edges `(i, j, conductance [S])`.
    pub edges: Vec<(u32, u32, f64)>,
    /// Nodes of the bottom electrode (0 V).
    pub bottom: Vec<u32>,
    /// Nodes of the top electrode (dV).
    pub top: Vec<u32>,
    /// Conducting depth H [m].
    pub conducting_depth_m: f64,
    /// Plate area S [m^2].
    pub area_m2: f64,
    /// Potential difference dV [V].
    pub delta_v: f64,
}

/// How a contact conducts.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Conductance {
    /// Eq. 6.3: `G = d_c sigma_m`.
    Contact {
        /// Material conductivity [S/m].
        sigma_m: f64,
    },
    /// Eq. 5.8: `G = d_c sigma_v + pi sigma_s / ln(d / d_c)`.
    VolumeSurface {
        /// Volume conductivity [S/m].
        sigma_v: f64,
        /// Surface conductivity [S].
        sigma_s: f64,
    },
}

impl Conductance {
    /// The conductance of a contact of diameter `dc` between particles of mean diameter `d` [S].
    pub fn of(self, dc: f64, d: f64) -> f64 {
        match self {
            Conductance::Contact { sigma_m } => dc * sigma_m,
            Conductance::VolumeSurface { sigma_v, sigma_s } => {
                dc * sigma_v + std::f64::consts::PI * sigma_s / (d / dc).ln().max(f64::MIN_POSITIVE)
            }
        }
    }
}

/// A packing turned into a network, with what was left out.
#[derive(Debug, Clone, PartialEq)]
pub struct PackingNetwork {
    /// The network (nodes are particle indices).
    pub network: Network,
    /// Particles above the top electrode plane, left out.
    pub above_top: usize,
    /// The contacts' normal-force proxy (Hertz `sqrt(Rbar) xi^(3/2)`), one per edge.
    pub force_proxy: Vec<f64>,
    /// Each particle's centre height [m].
    pub heights: Vec<f64>,
}

impl Network {
    /// The network of a packing: overlapping pairs conduct by `conductance`
    /// with contact diameters `2 sqrt(Rbar xi) * correction` (2.51).
    pub fn from_packing(
        packing: &Packing,
        conductance: Conductance,
        correction: f64,
    ) -> Result<PackingNetwork, NetworkError> {
        // The thesis drops the top 10 % of the packing (physics.md section 4).
        Network::from_packing_below(packing, conductance, correction, 0.9 * packing.height())
    }

    /// The network of the packing below the plane `plane_m` above the plate:
    /// particles cut by the plane form the top electrode, those wholly above
    /// it are left out. This measures sigma_eff at a chosen depth.
    pub fn from_packing_below(
        packing: &Packing,
        conductance: Conductance,
        correction: f64,
        plane_m: f64,
    ) -> Result<PackingNetwork, NetworkError> {
        let n = packing.positions.len();
        let plane = plane_m;
        let mut bottom = Vec::new();
        let mut top = Vec::new();
        let mut keep = vec![true; n];
        let mut above_top = 0;
        for (i, kept) in keep.iter_mut().enumerate() {
            let (y, r) = (packing.positions[i][1], packing.radii[i]);
            if y - r >= plane {
                *kept = false;
                above_top += 1;
            } else if y + r > plane {
                top.push(i as u32);
            } else if y - r <= 1e-3 * r {
                bottom.push(i as u32);
            }
        }
        let mut edges = Vec::new();
        let mut force_proxy = Vec::new();
        for (i, j, distance) in packing.touching_pairs(1.0) {
            if !(keep[i] && keep[j]) {
                continue;
            }
            let (ri, rj) = (packing.radii[i], packing.radii[j]);
            let overlap = ri + rj - distance;
            let reduced = ri * rj / (ri + rj);
            let dc = 2.0 * (reduced * overlap).sqrt() * correction;
            edges.push((i as u32, j as u32, conductance.of(dc, ri + rj)));
            force_proxy.push(reduced.sqrt() * overlap.powf(1.5));
        }
        let mean = |set: &[u32]| set.iter().map(|&i| packing.positions[i as usize][1]).sum::<f64>() / set.len() as f64;
        if bottom.is_empty() || top.is_empty() {
            return Err(NetworkError::Geometry(format!(
                "the packing has {} particles touching the plate and {} cut by the top plane; both electrodes are needed",
                bottom.len(),
                top.len()
            )));
        }
        let conducting_depth_m = mean(&top) - mean(&bottom);
        Ok(PackingNetwork {
            network: Network {
                nodes: n,
                edges,
                bottom,
                top,
                conducting_depth_m,
                area_m2: packing.box_x_m * packing.box_z_m,
                delta_v: 1.0,
            },
            above_top,
            force_proxy,
            heights: packing.positions.iter().map(|p| p[1]).collect(),
        })
    }

    /// Checks conductances and node indices.
    pub fn validate(&self) -> Result<(), NetworkError> {
        for (edge, &(i, j, g)) in self.edges.iter().enumerate() {
            for node in [i, j] {
                if node as usize >= self.nodes {
                    return Err(NetworkError::BadNode {
                        node: node as usize,
                        nodes: self.nodes,
                    });
                }
            }
            if !(g.is_finite() && g > 0.0) {
                return Err(NetworkError::BadConductance {
                    edge,
                    i: i as usize,
                    j: j as usize,
                    conductance: g,
                });
            }
        }
        for &node in self.bottom.iter().chain(&self.top) {
            if node as usize >= self.nodes {
                return Err(NetworkError::BadNode {
                    node: node as usize,
                    nodes: self.nodes,
                });
            }
        }
        if !(self.conducting_depth_m > 0.0 && self.area_m2 > 0.0 && self.delta_v != 0.0) {
            return Err(NetworkError::Geometry(format!(
                "conducting depth {} m, area {} m^2 and dV {} V must be positive",
                self.conducting_depth_m, self.area_m2, self.delta_v
            )));
        }
        Ok(())
    }
}

/// A random lattice network after shared/bench/network's construction:
/// nodes on an `n x n x n` grid (spacing 10 um), each lattice bond present
/// with probability `bond_probability` (5/6 gives mean coordination 5),
/// conductances log-normal over about 2.4 decades, periodic sideways, the
/// bottom and top layers the electrodes.
pub fn lattice_network(n: usize, bond_probability: f64, seed: u64) -> Network {
    use rand::{RngExt, SeedableRng};
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let index = |x: usize, y: usize, z: usize| ((y * n + z) * n + x) as u32;
    let mut edges = Vec::with_capacity(3 * n * n * n);
    for y in 0..n {
        for z in 0..n {
            for x in 0..n {
                let mut bonds = vec![index((x + 1) % n, y, z), index(x, y, (z + 1) % n)];
                if y + 1 < n {
                    bonds.push(index(x, y + 1, z));
                }
                for other in bonds {
                    if rng.random::<f64>() < bond_probability {
                        edges.push((index(x, y, z), other, (rng.random::<f64>() * 5.5 - 2.75).exp()));
                    }
                }
            }
        }
    }
    Network {
        nodes: n * n * n,
        edges,
        bottom: (0..n * n).map(|k| k as u32).collect(),
        top: ((n - 1) * n * n..n * n * n).map(|k| k as u32).collect(),
        conducting_depth_m: (n - 1) as f64 * 1e-5,
        area_m2: (n * n) as f64 * 1e-10,
        delta_v: 1.0,
    }
}

/// The reference figures a test network may carry.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Reference {
    /// sigma_eff of an independent solver [S/m].
    pub sigma_eff_s_per_m: Option<f64>,
    /// Nodes it removed.
    pub nodes_removed: Option<usize>,
}

impl Network {
    /// Reads the `shared/bench/network` format: `meta.toml` (nodes,
    /// conducting_depth_m, area_m2, delta_v and reference values),
    /// `electrodes.csv` (`node,potential_v`, 0 or dV) and the text of
    /// `edges.csv` (`i,j,conductance_s`).
    pub fn from_bench_text(meta: &str, electrodes: &str, edges: &str) -> Result<(Network, Reference), String> {
        let meta: toml::Table = toml::from_str(meta).map_err(|e| format!("meta.toml: {e}"))?;
        let number = |key: &str| -> Result<f64, String> {
            meta.get(key)
                .and_then(|v| v.as_float().or_else(|| v.as_integer().map(|i| i as f64)))
                .ok_or_else(|| format!("meta.toml has no number '{key}'"))
        };
        let nodes = number("nodes")? as usize;
        let delta_v = number("delta_v")?;
        let mut bottom = Vec::new();
        let mut top = Vec::new();
        for (line_number, line) in electrodes.lines().enumerate().skip(1) {
            let Some((node, potential)) = line.split_once(',') else {
                continue;
            };
            let node: u32 = node
                .trim()
                .parse()
                .map_err(|_| format!("electrodes.csv line {}: bad node '{node}'", line_number + 1))?;
            let potential: f64 = potential
                .trim()
                .parse()
                .map_err(|_| format!("electrodes.csv line {}: bad potential '{potential}'", line_number + 1))?;
            if potential == 0.0 {
                bottom.push(node);
            } else if (potential - delta_v).abs() <= 1e-12 * delta_v.abs() {
                top.push(node);
            } else {
                return Err(format!(
                    "electrodes.csv line {}: potential {potential} V is neither 0 nor dV",
                    line_number + 1
                ));
            }
        }
        let mut list = Vec::new();
        for (line_number, line) in edges.lines().enumerate().skip(1) {
            if line.trim().is_empty() {
                continue;
            }
            let mut fields = line.split(',');
            let mut next = || fields.next().map(str::trim).unwrap_or("");
            let (i, j, g) = (next(), next(), next());
            let bad = || format!("edges.csv line {}: '{line}' is not i,j,conductance_s", line_number + 1);
            list.push((
                i.parse().map_err(|_| bad())?,
                j.parse().map_err(|_| bad())?,
                g.parse().map_err(|_| bad())?,
            ));
        }
        let network = Network {
            nodes,
            edges: list,
            bottom,
            top,
            conducting_depth_m: number("conducting_depth_m")?,
            area_m2: number("area_m2")?,
            delta_v,
        };
        let reference = Reference {
            sigma_eff_s_per_m: number("sigma_eff_reference_s_per_m").ok(),
            nodes_removed: number("nodes_removed_reference").ok().map(|v| v as usize),
        };
        Ok((network, reference))
    }
}

/// Which nodes take part: joined to both electrodes, minus dangling trees.
#[derive(Debug, Clone, PartialEq)]
pub struct Pruning {
    /// Kept nodes.
    pub kept: Vec<bool>,
    /// Nodes not joined to both electrodes.
    pub floating: usize,
    /// Free nodes removed as dangling trees.
    pub dangling: usize,
}

fn adjacency(nodes: usize, edges: &[(u32, u32, f64)]) -> (Vec<usize>, Vec<(u32, usize)>) {
    let mut offsets = vec![0usize; nodes + 1];
    for &(i, j, _) in edges {
        offsets[i as usize + 1] += 1;
        offsets[j as usize + 1] += 1;
    }
    for k in 0..nodes {
        offsets[k + 1] += offsets[k];
    }
    let mut fill = offsets.clone();
    let mut neighbours = vec![(0u32, 0usize); 2 * edges.len()];
    for (e, &(i, j, _)) in edges.iter().enumerate() {
        neighbours[fill[i as usize]] = (j, e);
        fill[i as usize] += 1;
        neighbours[fill[j as usize]] = (i, e);
        fill[j as usize] += 1;
    }
    (offsets, neighbours)
}

/// Removes floating clusters and dangling trees.
pub fn prune(network: &Network) -> Pruning {
    let n = network.nodes;
    let (offsets, neighbours) = adjacency(n, &network.edges);
    // Each electrode is one equipotential bus (joined by the supply), so a
    // search may pass through it: a cluster hanging off the bottom electrode
    // alone is joined to both, carries no current, and goes with the
    // dangling trees below. This is shared/bench/network's count (145 and
    // 16,671 nodes on its two test networks).
    let reach = |seeds: &[u32]| {
        let mut seen = vec![false; n];
        let mut stack: Vec<u32> = seeds.to_vec();
        for &s in seeds {
            seen[s as usize] = true;
        }
        while let Some(v) = stack.pop() {
            for &(w, _) in &neighbours[offsets[v as usize]..offsets[v as usize + 1]] {
                if !seen[w as usize] {
                    seen[w as usize] = true;
                    stack.push(w);
                }
            }
        }
        seen
    };
    let from_bottom = reach(&network.bottom);
    let from_top = reach(&network.top);
    let mut kept: Vec<bool> = (0..n).map(|v| from_bottom[v] && from_top[v]).collect();
    let floating = kept.iter().filter(|&&k| !k).count();
    // Strip dangling trees: free nodes with a single kept neighbour.
    let mut fixed = vec![false; n];
    for &v in network.bottom.iter().chain(&network.top) {
        fixed[v as usize] = true;
    }
    let mut degree: Vec<usize> = (0..n)
        .map(|v| {
            neighbours[offsets[v]..offsets[v + 1]]
                .iter()
                .filter(|(w, _)| kept[*w as usize])
                .count()
        })
        .collect();
    let mut stack: Vec<usize> = (0..n).filter(|&v| kept[v] && !fixed[v] && degree[v] <= 1).collect();
    let mut dangling = 0;
    while let Some(v) = stack.pop() {
        if !kept[v] {
            continue;
        }
        kept[v] = false;
        dangling += 1;
        for &(w, _) in &neighbours[offsets[v]..offsets[v + 1]] {
            let w = w as usize;
            if kept[w] {
                degree[w] -= 1;
                if !fixed[w] && degree[w] <= 1 {
                    stack.push(w);
                }
            }
        }
    }
    Pruning {
        kept,
        floating,
        dangling,
    }
}

/// A chain of free nodes of degree two between two junctions, replaced by
/// one edge of the series conductance.
#[derive(Debug, Clone, PartialEq)]
struct Chain {
    /// The junctions at its ends (equal for a loop, which carries nothing).
    ends: (u32, u32),
    /// Internal nodes, from the first end, with the resistance from it to each [ohm].
    nodes: Vec<(u32, f64)>,
    /// Resistance end to end [ohm].
    resistance: f64,
}

/// A network with its chains of degree-two nodes eliminated (exactly: a
/// node with two contacts passes all its current on, so the chain is one
/// resistor in series), for the direct and CG solvers. Loose packings are
/// mostly such chains.
struct SeriesReduced {
    /// The junctions' network: node indices are the original ones.
    network: Network,
    /// Kept nodes that are junctions.
    kept: Vec<bool>,
    /// The eliminated chains, to recover their potentials.
    chains: Vec<Chain>,
}

fn series_reduce(network: &Network, kept: &[bool]) -> SeriesReduced {
    let n = network.nodes;
    let edges: Vec<(u32, u32, f64)> = network
        .edges
        .iter()
        .copied()
        .filter(|&(i, j, _)| kept[i as usize] && kept[j as usize])
        .collect();
    let (offsets, neighbours) = adjacency(n, &edges);
    let mut fixed = vec![false; n];
    for &v in network.bottom.iter().chain(&network.top) {
        fixed[v as usize] = true;
    }
    // Two distinct contacts (a self-contact would be listed twice as one).
    let internal: Vec<bool> = (0..n)
        .map(|v| {
            kept[v]
                && !fixed[v]
                && offsets[v + 1] - offsets[v] == 2
                && neighbours[offsets[v]].1 != neighbours[offsets[v] + 1].1
        })
        .collect();
    let mut used = vec![false; edges.len()];
    let mut reduced_edges = Vec::new();
    let mut chains = Vec::new();
    for a in 0..n {
        if !kept[a] || internal[a] {
            continue;
        }
        for &(first, e0) in &neighbours[offsets[a]..offsets[a + 1]] {
            if used[e0] {
                continue;
            }
            used[e0] = true;
            if !internal[first as usize] {
                reduced_edges.push(edges[e0]);
                continue;
            }
            // Walk the chain to the next junction.
            let mut resistance = 1.0 / edges[e0].2;
            let mut nodes = vec![(first, resistance)];
            let (mut at, mut came_by) = (first as usize, e0);
            loop {
                let &(next, e) = neighbours[offsets[at]..offsets[at + 1]]
                    .iter()
                    .find(|&&(_, e)| e != came_by)
                    .unwrap_or(&neighbours[offsets[at]]);
                used[e] = true;
                resistance += 1.0 / edges[e].2;
                if !internal[next as usize] {
                    let ends = (a as u32, next);
                    if ends.0 != ends.1 {
                        reduced_edges.push((ends.0, ends.1, 1.0 / resistance));
                    }
                    chains.push(Chain {
                        ends,
                        nodes,
                        resistance,
                    });
                    break;
                }
                nodes.push((next, resistance));
                (at, came_by) = (next as usize, e);
            }
        }
    }
    let kept_junctions: Vec<bool> = (0..n).map(|v| kept[v] && !internal[v]).collect();
    SeriesReduced {
        network: Network {
            edges: reduced_edges,
            ..network.clone()
        },
        kept: kept_junctions,
        chains,
    }
}

/// The potentials of the chains' internal nodes, from their ends': linear
/// in the resistance along the chain (a loop sits at its junction's).
fn recover_chains(chains: &[Chain], potentials: &mut [f64]) {
    for chain in chains {
        let (va, vb) = (potentials[chain.ends.0 as usize], potentials[chain.ends.1 as usize]);
        for &(v, r) in &chain.nodes {
            potentials[v as usize] = if chain.ends.0 == chain.ends.1 {
                va
            } else {
                va + (vb - va) * r / chain.resistance
            };
        }
    }
}

/// The solvers.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Solver {
    /// Gauss-Seidel sweeps, as in the thesis.
    GaussSeidel,
    /// Conjugate gradients with a Jacobi (diagonal) preconditioner.
    ConjugateGradient,
    /// Sparse Cholesky (faer, AMD ordering).
    Direct,
}

impl Solver {
    /// Every solver.
    pub const ALL: [Solver; 3] = [Solver::GaussSeidel, Solver::ConjugateGradient, Solver::Direct];

    /// Name on the command line and in files.
    pub fn name(self) -> &'static str {
        match self {
            Solver::GaussSeidel => "gauss-seidel",
            Solver::ConjugateGradient => "cg",
            Solver::Direct => "direct",
        }
    }
}

/// Solver settings.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SolveOptions {
    /// Relative residual `||b - A u|| / ||b||` to reach.
    pub tolerance: f64,
    /// Iteration (sweep) cap.
    pub max_iterations: usize,
    /// Gauss-Seidel: residual checked every this many sweeps.
    pub check_every: usize,
}

impl Default for SolveOptions {
    fn default() -> Self {
        SolveOptions {
            tolerance: 1e-12,
            max_iterations: 1_000_000,
            check_every: 20,
        }
    }
}

/// The reduced system `A u_f = b` over the kept free nodes.
#[derive(Debug, Clone)]
pub struct System {
    /// Free node of each unknown.
    pub free_nodes: Vec<u32>,
    /// Unknown index of each node (`u32::MAX` for fixed or removed).
    pub unknown: Vec<u32>,
    /// CSR rows of the off-diagonal part of A (negative conductances).
    pub row_offsets: Vec<usize>,
    /// Columns.
    pub columns: Vec<u32>,
    /// Values.
    pub values: Vec<f64>,
    /// Diagonal of A.
    pub diagonal: Vec<f64>,
    /// Right-hand side.
    pub rhs: Vec<f64>,
    /// Potential of every node with fixed ones set (free ones 0).
    pub base_potential: Vec<f64>,
}

impl System {
    /// Builds the reduced Laplacian of the kept nodes.
    pub fn new(network: &Network, kept: &[bool]) -> System {
        let n = network.nodes;
        let mut potential = vec![f64::NAN; n];
        let mut is_fixed = vec![false; n];
        for &v in &network.bottom {
            potential[v as usize] = 0.0;
            is_fixed[v as usize] = true;
        }
        for &v in &network.top {
            potential[v as usize] = network.delta_v;
            is_fixed[v as usize] = true;
        }
        let free_nodes: Vec<u32> = (0..n as u32)
            .filter(|&v| kept[v as usize] && !is_fixed[v as usize])
            .collect();
        let mut unknown = vec![u32::MAX; n];
        for (k, &v) in free_nodes.iter().enumerate() {
            unknown[v as usize] = k as u32;
        }
        let m = free_nodes.len();
        let mut diagonal = vec![0.0; m];
        let mut rhs = vec![0.0; m];
        let mut counts = vec![0usize; m + 1];
        for &(i, j, _) in &network.edges {
            let (i, j) = (i as usize, j as usize);
            if !(kept[i] && kept[j]) {
                continue;
            }
            if unknown[i] != u32::MAX && unknown[j] != u32::MAX {
                counts[unknown[i] as usize + 1] += 1;
                counts[unknown[j] as usize + 1] += 1;
            }
        }
        for k in 0..m {
            counts[k + 1] += counts[k];
        }
        let row_offsets = counts.clone();
        let mut fill = counts;
        let mut columns = vec![0u32; row_offsets[m]];
        let mut values = vec![0.0; row_offsets[m]];
        for &(i, j, g) in &network.edges {
            let (i, j) = (i as usize, j as usize);
            if !(kept[i] && kept[j]) {
                continue;
            }
            let (ui, uj) = (unknown[i], unknown[j]);
            if ui != u32::MAX {
                diagonal[ui as usize] += g;
            }
            if uj != u32::MAX {
                diagonal[uj as usize] += g;
            }
            match (ui != u32::MAX, uj != u32::MAX) {
                (true, true) => {
                    columns[fill[ui as usize]] = uj;
                    values[fill[ui as usize]] = -g;
                    fill[ui as usize] += 1;
                    columns[fill[uj as usize]] = ui;
                    values[fill[uj as usize]] = -g;
                    fill[uj as usize] += 1;
                }
                (true, false) => rhs[ui as usize] += g * potential[j],
                (false, true) => rhs[uj as usize] += g * potential[i],
                (false, false) => {}
            }
        }
        let base_potential = potential.iter().map(|p| if p.is_nan() { 0.0 } else { *p }).collect();
        System {
            free_nodes,
            unknown,
            row_offsets,
            columns,
            values,
            diagonal,
            rhs,
            base_potential,
        }
    }

    /// `y = A x` (parallel over rows).
    pub fn multiply(&self, x: &[f64], y: &mut [f64]) {
        y.par_iter_mut().enumerate().with_min_len(4096).for_each(|(k, out)| {
            let mut sum = self.diagonal[k] * x[k];
            for p in self.row_offsets[k]..self.row_offsets[k + 1] {
                sum += self.values[p] * x[self.columns[p] as usize];
            }
            *out = sum;
        });
    }

    /// `||b - A x|| / ||b||`.
    pub fn relative_residual(&self, x: &[f64]) -> f64 {
        let mut ax = vec![0.0; x.len()];
        self.multiply(x, &mut ax);
        let r: f64 = ax
            .iter()
            .zip(&self.rhs)
            .map(|(a, b)| (b - a) * (b - a))
            .sum::<f64>()
            .sqrt();
        let b: f64 = self.rhs.iter().map(|b| b * b).sum::<f64>().sqrt();
        if b > 0.0 { r / b } else { r }
    }
}

/// A solution of the network.
#[derive(Debug, Clone, PartialEq)]
pub struct Solution {
    /// Solver used.
    pub solver: Solver,
    /// Potential of every node [V]; NaN for removed nodes.
    pub potentials: Vec<f64>,
    /// Current through every edge from i to j [A]; 0 for removed ones.
    pub currents: Vec<f64>,
    /// Effective conductivity `I H / (S dV)` [S/m].
    pub sigma_eff: f64,
    /// Current into the top electrode [A].
    pub current_a: f64,
    /// Final relative residual.
    pub residual: f64,
    /// Iterations (sweeps for Gauss-Seidel, 1 for direct).
    pub iterations: usize,
    /// Wall time [s].
    pub seconds: f64,
    /// Whether the tolerance was reached.
    pub converged: bool,
    /// Gauss-Seidel: (sweep, residual) every `check_every` sweeps.
    pub history: Vec<(usize, f64)>,
    /// Nodes removed as not joined to both electrodes.
    pub removed_floating: usize,
    /// Nodes removed as dangling trees.
    pub removed_dangling: usize,
    /// Why sigma_eff is zero, if it is.
    pub no_path: Option<String>,
}

/// Solves `network` with `solver`.
pub fn solve(network: &Network, solver: Solver, options: &SolveOptions) -> Result<Solution, NetworkError> {
    network.validate()?;
    let start = Instant::now();
    let pruning = prune(network);
    let connected = network.bottom.iter().any(|&v| pruning.kept[v as usize]);
    if !connected {
        return Ok(Solution {
            solver,
            potentials: vec![f64::NAN; network.nodes],
            currents: vec![0.0; network.edges.len()],
            sigma_eff: 0.0,
            current_a: 0.0,
            residual: 0.0,
            iterations: 0,
            seconds: start.elapsed().as_secs_f64(),
            converged: true,
            history: Vec::new(),
            removed_floating: pruning.floating,
            removed_dangling: pruning.dangling,
            no_path: Some("no chain of contacts joins the bottom electrode to the top one".to_string()),
        });
    }
    // Gauss-Seidel solves the whole network, as the thesis does; the others
    // solve the junctions' network and recover the chains exactly.
    let reduced = (solver != Solver::GaussSeidel).then(|| series_reduce(network, &pruning.kept));
    let system = match &reduced {
        Some(r) => System::new(&r.network, &r.kept),
        None => System::new(network, &pruning.kept),
    };
    let m = system.free_nodes.len();
    let mut x = vec![0.0; m];
    let (iterations, history, residual) = match solver {
        Solver::GaussSeidel => gauss_seidel(&system, &mut x, options),
        Solver::ConjugateGradient => conjugate_gradient(&system, &mut x, options),
        Solver::Direct => {
            direct(&system, &mut x)?;
            (1, Vec::new(), system.relative_residual(&x))
        }
    };
    let mut potentials = system.base_potential.clone();
    for (k, &v) in system.free_nodes.iter().enumerate() {
        potentials[v as usize] = x[k];
    }
    if let Some(r) = &reduced {
        recover_chains(&r.chains, &mut potentials);
    }
    for (v, p) in potentials.iter_mut().enumerate() {
        if !pruning.kept[v] {
            *p = f64::NAN;
        }
    }
    let mut is_top = vec![false; network.nodes];
    for &v in &network.top {
        is_top[v as usize] = true;
    }
    let mut current_a = 0.0;
    let currents: Vec<f64> = network
        .edges
        .iter()
        .map(|&(i, j, g)| {
            let (i, j) = (i as usize, j as usize);
            if !(pruning.kept[i] && pruning.kept[j]) {
                return 0.0;
            }
            let current = g * (potentials[i] - potentials[j]);
            if is_top[i] && !is_top[j] {
                current_a += current;
            } else if is_top[j] && !is_top[i] {
                current_a -= current;
            }
            current
        })
        .collect();
    Ok(Solution {
        solver,
        potentials,
        currents,
        sigma_eff: current_a * network.conducting_depth_m / (network.area_m2 * network.delta_v),
        current_a,
        converged: residual <= options.tolerance || solver == Solver::Direct,
        residual,
        iterations,
        seconds: start.elapsed().as_secs_f64(),
        history,
        removed_floating: pruning.floating,
        removed_dangling: pruning.dangling,
        no_path: None,
    })
}

fn gauss_seidel(system: &System, x: &mut [f64], options: &SolveOptions) -> (usize, Vec<(usize, f64)>, f64) {
    let mut history = Vec::new();
    let mut residual = system.relative_residual(x);
    let mut sweep = 0;
    while sweep < options.max_iterations && residual > options.tolerance {
        for k in 0..x.len() {
            let mut sum = system.rhs[k];
            for p in system.row_offsets[k]..system.row_offsets[k + 1] {
                sum -= system.values[p] * x[system.columns[p] as usize];
            }
            x[k] = sum / system.diagonal[k];
        }
        sweep += 1;
        if sweep % options.check_every.max(1) == 0 {
            residual = system.relative_residual(x);
            history.push((sweep, residual));
        }
    }
    residual = system.relative_residual(x);
    (sweep, history, residual)
}

fn conjugate_gradient(system: &System, x: &mut [f64], options: &SolveOptions) -> (usize, Vec<(usize, f64)>, f64) {
    // Three passes an iteration instead of five: the product with p yields
    // p . Ap as it goes, and one pass updates x and r, applies the Jacobi
    // preconditioner and sums r.r and r.z.
    let m = x.len();
    let b_norm = system
        .rhs
        .iter()
        .map(|b| b * b)
        .sum::<f64>()
        .sqrt()
        .max(f64::MIN_POSITIVE);
    let inverse_diagonal: Vec<f64> = system.diagonal.iter().map(|d| 1.0 / d).collect();
    let mut r = system.rhs.clone(); // x = 0
    let mut z: Vec<f64> = r.iter().zip(&inverse_diagonal).map(|(r, d)| r * d).collect();
    let mut p = z.clone();
    let mut ap = vec![0.0; m];
    let mut rz: f64 = r.iter().zip(&z).map(|(a, b)| a * b).sum();
    let mut iterations = 0;
    let mut residual = r.iter().map(|v| v * v).sum::<f64>().sqrt() / b_norm;
    let mut history = Vec::new();
    while iterations < options.max_iterations && residual > options.tolerance {
        let p_ap: f64 = ap
            .par_iter_mut()
            .enumerate()
            .with_min_len(4096)
            .map(|(k, out)| {
                let mut sum = system.diagonal[k] * p[k];
                for q in system.row_offsets[k]..system.row_offsets[k + 1] {
                    sum += system.values[q] * p[system.columns[q] as usize];
                }
                *out = sum;
                sum * p[k]
            })
            .sum();
        let alpha = rz / p_ap;
        let (r_sq, rz_new): (f64, f64) = x
            .par_iter_mut()
            .zip(r.par_iter_mut())
            .zip(z.par_iter_mut())
            .zip(p.par_iter().zip(ap.par_iter()).zip(inverse_diagonal.par_iter()))
            .with_min_len(4096)
            .map(|(((x, r), z), ((p, ap), d))| {
                *x += alpha * p;
                *r -= alpha * ap;
                *z = *r * d;
                (*r * *r, *z * *r)
            })
            .reduce(|| (0.0, 0.0), |a, b| (a.0 + b.0, a.1 + b.1));
        residual = r_sq.sqrt() / b_norm;
        iterations += 1;
        if residual <= options.tolerance {
            break;
        }
        let beta = rz_new / rz;
        rz = rz_new;
        p.par_iter_mut()
            .zip(z.par_iter())
            .with_min_len(4096)
            .for_each(|(p, z)| *p = z + beta * *p);
        if iterations % 50 == 0 {
            history.push((iterations, residual));
        }
    }
    // Report the true residual, not the recurrence's.
    (iterations, history, system.relative_residual(x))
}

fn direct(system: &System, x: &mut [f64]) -> Result<(), NetworkError> {
    use faer::linalg::solvers::Solve;
    use faer::sparse::{SparseColMat, Triplet};
    let m = x.len();
    if m == 0 {
        return Ok(());
    }
    let mut triplets = Vec::with_capacity(m + system.values.len() / 2);
    for k in 0..m {
        triplets.push(Triplet::new(k, k, system.diagonal[k]));
        for p in system.row_offsets[k]..system.row_offsets[k + 1] {
            let c = system.columns[p] as usize;
            if c > k {
                triplets.push(Triplet::new(c, k, system.values[p]));
            }
        }
    }
    let matrix = SparseColMat::<usize, f64>::try_new_from_triplets(m, m, &triplets)
        .map_err(|e| NetworkError::Factorisation(format!("{e:?}")))?;
    let factor = matrix
        .sp_cholesky(faer::Side::Lower)
        .map_err(|e| NetworkError::Factorisation(format!("{e:?}")))?;
    let mut rhs = faer::Mat::<f64>::from_fn(m, 1, |i, _| system.rhs[i]);
    factor.solve_in_place(rhs.as_mut());
    for (k, value) in x.iter_mut().enumerate() {
        *value = rhs[(k, 0)];
    }
    Ok(())
}

/// What carries the current: particles and contacts carrying more than
/// `fraction` of the mean contact current of the conducting contacts.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize)]
pub struct Backbone {
    /// Fraction of the particles (all nodes) in the backbone.
    pub particle_fraction: f64,
    /// Fraction of the contacts (all edges) in the backbone.
    pub contact_fraction: f64,
}

/// The current-carrying backbone (beyond the thesis; tests Chapter 6's
/// premise that loose packings hold chains that carry nothing).
pub fn backbone(network: &Network, solution: &Solution, fraction: f64) -> Backbone {
    let magnitudes: Vec<f64> = solution.currents.iter().map(|c| c.abs()).collect();
    let carrying: Vec<f64> = magnitudes.iter().copied().filter(|&c| c > 0.0).collect();
    if carrying.is_empty() {
        return Backbone {
            particle_fraction: 0.0,
            contact_fraction: 0.0,
        };
    }
    let mean = carrying.iter().sum::<f64>() / carrying.len() as f64;
    let threshold = fraction * mean;
    let mut in_backbone = vec![false; network.nodes];
    let mut contacts = 0;
    for (&(i, j, _), &c) in network.edges.iter().zip(&magnitudes) {
        if c > threshold {
            contacts += 1;
            in_backbone[i as usize] = true;
            in_backbone[j as usize] = true;
        }
    }
    Backbone {
        particle_fraction: in_backbone.iter().filter(|&&b| b).count() as f64 / network.nodes as f64,
        contact_fraction: contacts as f64 / network.edges.len().max(1) as f64,
    }
}

/// Spearman rank correlation of two series (average ranks for ties).
pub fn rank_correlation(a: &[f64], b: &[f64]) -> f64 {
    fn ranks(v: &[f64]) -> Vec<f64> {
        let mut order: Vec<usize> = (0..v.len()).collect();
        order.sort_by(|&x, &y| v[x].total_cmp(&v[y]));
        let mut rank = vec![0.0; v.len()];
        let mut k = 0;
        while k < order.len() {
            let mut end = k;
            while end + 1 < order.len() && v[order[end + 1]].total_cmp(&v[order[k]]).is_eq() {
                end += 1;
            }
            let average = 0.5 * (k + end) as f64;
            for &index in &order[k..=end] {
                rank[index] = average;
            }
            k = end + 1;
        }
        rank
    }
    crate::analysis::correlation(&ranks(a), &ranks(b))
}

#[cfg(test)]
mod tests;
