//! The three cables of section 6, advanced for `L` environments in lock step.
//!
//! Layout: one array of rows, each row holding one coordinate of one node for all `L` lanes
//! (environments), so every loop over lanes is a contiguous run the compiler vectorises, and
//! with `L = 1` the loops over rows vectorise instead. Rows, with n_x = N_AB + N_BC − 1:
//!
//! - `0 .. n_x`: x of the chain A … B … C (surface nodes 0..N_AB, then underwater nodes 1..N_BC,
//!   B shared),
//! - `n_x .. 2·n_x`: y of the same chain,
//! - `2·n_x .. 2·n_x + N_BC`: z of the underwater chain.
//!
//! Every junction between the stacked chains is a pinned node (A, B, C), so one second
//! difference over all rows is exactly the chains' Laplacians; pinned rows get zero coefficients
//! and never move by themselves. The state kept per node is W = h·v (the substep displacement):
//! `v ← (v + h·a)/(1 + C·h); x ← x + h·v` becomes `W ← W·c1 + lap·c2 + c3; x ← x + W` with
//! c1 = 1/(1 + C·h), c2 = h²K/(1 + C·h) and c3 = −h²g_w/(1 + C·h) on the z chain.
//!
//! Cost per environment step: `substeps × rows × ~8` flops (10 × 66 × 8 ≈ 5k for the spec),
//! then `2·(N_AB + N_BC)` square roots for the lengths.

use crate::config::EnvConfig;

/// Cable lengths after a step (section 6 outputs).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CableLengths {
    /// L_AB: horizontal length of the surface cable.
    pub ab: f64,
    /// L_BC(A): horizontal length of the underwater cable.
    pub bc_a: f64,
    /// L_BC(L): vertical length of the underwater cable, Σ|Δz|.
    pub bc_l: f64,
    /// ‖R_BC‖: true 3-D length of the underwater cable.
    pub bc_3d: f64,
    /// Winch tension: K · length of the first surface segment.
    pub winch_tension: f64,
}

impl CableLengths {
    /// l_t = [L_AB, L_BC(A), L_BC(L)], the winch model's target.
    pub fn l(&self) -> [f64; 3] {
        [self.ab, self.bc_a, self.bc_l]
    }
}

/// The moving end points of one environment: the buoy B (at z = 0) and the robot C.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct CableEnds {
    /// Buoy (x, y).
    pub b: [f64; 2],
    /// Robot (x, y, z), z = −h_r.
    pub c: [f64; 3],
}

/// Row indices of the stacked layout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
struct Layout {
    n_ab: usize,
    n_bc: usize,
    n_x: usize,
    rows: usize,
}

impl Layout {
    fn new(n_ab: usize, n_bc: usize) -> Self {
        let n_x = n_ab + n_bc - 1;
        Self {
            n_ab,
            n_bc,
            n_x,
            rows: 2 * n_x + n_bc,
        }
    }
    fn a_x(&self) -> usize {
        0
    }
    fn b_x(&self) -> usize {
        self.n_ab - 1
    }
    fn c_x(&self) -> usize {
        self.n_x - 1
    }
    fn a_y(&self) -> usize {
        self.n_x
    }
    fn b_y(&self) -> usize {
        self.n_x + self.n_ab - 1
    }
    fn c_y(&self) -> usize {
        2 * self.n_x - 1
    }
    fn b_z(&self) -> usize {
        2 * self.n_x
    }
    fn c_z(&self) -> usize {
        self.rows - 1
    }
    fn pinned(&self) -> [usize; 8] {
        [
            self.a_x(),
            self.b_x(),
            self.c_x(),
            self.a_y(),
            self.b_y(),
            self.c_y(),
            self.b_z(),
            self.c_z(),
        ]
    }
}

/// The cables of `L` environments.
#[derive(Clone, Debug)]
pub struct CableBlock<const L: usize> {
    layout: Layout,
    /// Node coordinates, flat `[rows][L]` (index `row · L + lane`).
    x: Vec<f64>,
    /// The next substep's coordinates (double buffer: the Jacobi update reads `x`, writes here).
    x_next: Vec<f64>,
    /// h · node velocity, flat `[rows][L]`; zero on pinned rows.
    w: Vec<f64>,
    c1: f64,
    /// Per element: h²K/(1 + C·h), 0 on pinned rows.
    c2: Vec<f64>,
    /// Per element: −h²g_w/(1 + C·h) on interior z rows, else 0.
    c3: Vec<f64>,
    substeps: u32,
    k_spring: f64,
    winch: [f64; 2],
    /// C·h²/(1 + C·h): times the water's velocity, the drift a surface node's W gains per
    /// substep in a current.
    drift: f64,
}

fn straight(p0: f64, p1: f64, i: usize, n: usize) -> f64 {
    let s = i as f64 / (n - 1) as f64;
    (1.0 - s) * p0 + s * p1
}

impl<const L: usize> CableBlock<L> {
    /// Cables for `L` environments, all lanes laid straight from A to the origin until reset.
    pub fn new(cfg: &EnvConfig) -> Self {
        let layout = Layout::new(cfg.n_ab, cfg.n_bc);
        let h = cfg.substep_s();
        let inv = 1.0 / (1.0 + cfg.c_drag * h);
        let mut c2 = vec![h * h * cfg.k_spring * inv; layout.rows * L];
        let mut c3 = vec![0.0; layout.rows * L];
        for z in c3.iter_mut().skip(layout.b_z() * L) {
            *z = -(h * h * inv) * cfg.g_w;
        }
        for r in layout.pinned() {
            c2[r * L..(r + 1) * L].fill(0.0);
            c3[r * L..(r + 1) * L].fill(0.0);
        }
        let mut block = Self {
            layout,
            x: vec![0.0; layout.rows * L],
            x_next: vec![0.0; layout.rows * L],
            w: vec![0.0; layout.rows * L],
            c1: inv,
            c2,
            c3,
            substeps: cfg.substeps,
            k_spring: cfg.k_spring,
            winch: [cfg.winch[0], cfg.winch[1]],
            drift: cfg.c_drag * h * h * inv,
        };
        for lane in 0..L {
            block.reset_lane(lane, &CableEnds::default());
        }
        block
    }

    /// Sets the surface water's velocity `w` for lane `lane`: the drag on the surface cable's
    /// interior nodes then acts on their velocity relative to the water. O(n_ab).
    pub fn set_water(&mut self, lane: usize, w: [f64; 2]) {
        let lo = self.layout;
        for i in 1..lo.n_ab - 1 {
            self.c3[i * L + lane] = self.drift * w[0];
            self.c3[(lo.n_x + i) * L + lane] = self.drift * w[1];
        }
    }

    /// Lays lane `lane`'s cables straight between their end points, at rest (section 4).
    pub fn reset_lane(&mut self, lane: usize, ends: &CableEnds) {
        let lo = self.layout;
        let a = self.winch;
        let x = &mut self.x;
        for i in 0..lo.n_ab {
            x[i * L + lane] = straight(a[0], ends.b[0], i, lo.n_ab);
            x[(lo.n_x + i) * L + lane] = straight(a[1], ends.b[1], i, lo.n_ab);
        }
        for j in 0..lo.n_bc {
            let r = lo.n_ab - 1 + j;
            x[r * L + lane] = straight(ends.b[0], ends.c[0], j, lo.n_bc);
            x[(lo.n_x + r) * L + lane] = straight(ends.b[1], ends.c[1], j, lo.n_bc);
            x[(lo.b_z() + j) * L + lane] = straight(0.0, ends.c[2], j, lo.n_bc);
        }
        for r in 0..lo.rows {
            self.w[r * L + lane] = 0.0;
            // Rows the update never writes (A and the last row) must agree in both buffers.
            self.x_next[r * L + lane] = self.x[r * L + lane];
        }
    }

    /// Advances every lane by one environment step while its end points move from `from` to
    /// `to` (interpolated linearly across the substeps; exactly `to` at the last one).
    ///
    /// Uses AVX2 when the CPU has it (checked once, at run time). Without fused multiply-add
    /// contraction the arithmetic is the same IEEE operations either way, so results are
    /// bit-identical with and without it.
    pub fn step(&mut self, from: &[CableEnds; L], to: &[CableEnds; L]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            #[allow(unsafe_code)]
            // SAFETY: `step_avx2` only requires AVX2, which the CPU was just checked to have.
            unsafe {
                self.step_avx2(from, to)
            };
            return;
        }
        self.step_kernel(from, to);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    fn step_avx2(&mut self, from: &[CableEnds; L], to: &[CableEnds; L]) {
        self.step_kernel(from, to);
    }

    #[inline(always)]
    fn step_kernel(&mut self, from: &[CableEnds; L], to: &[CableEnds; L]) {
        let lo = self.layout;
        let n = self.substeps;
        let c1 = self.c1;
        // The five moving pins, [pin][lane]: B_x, B_y, C_x, C_y, C_z.
        let pin_rows = [lo.b_x(), lo.b_y(), lo.c_x(), lo.c_y(), lo.c_z()];
        let coord = |e: &CableEnds, p: usize| [e.b[0], e.b[1], e.c[0], e.c[1], e.c[2]][p];
        let p0: [[f64; L]; 5] =
            std::array::from_fn(|p| std::array::from_fn(|l| coord(&from[l], p)));
        let p1: [[f64; L]; 5] = std::array::from_fn(|p| std::array::from_fn(|l| coord(&to[l], p)));
        let end = (lo.rows - 1) * L;
        for k in 1..=n {
            let s = f64::from(k) / f64::from(n);
            for (p, &row) in pin_rows.iter().enumerate() {
                let dst = &mut self.x[row * L..(row + 1) * L];
                if k < n {
                    for ((d, &a), &b) in dst.iter_mut().zip(&p0[p]).zip(&p1[p]) {
                        *d = a + s * (b - a);
                    }
                } else {
                    dst.copy_from_slice(&p1[p]);
                }
            }
            // Jacobi order: every node is updated from the positions at the start of the
            // substep, read from `x` and written to `x_next`; one flat pass over all interior
            // elements, which the compiler vectorises whatever L is.
            let x = &self.x;
            let (left, mid, right) = (&x[..end - L], &x[L..end], &x[2 * L..]);
            for (((((xn, w), &c2), &c3), (&l, &c)), &r) in self.x_next[L..end]
                .iter_mut()
                .zip(&mut self.w[L..end])
                .zip(&self.c2[L..end])
                .zip(&self.c3[L..end])
                .zip(left.iter().zip(mid))
                .zip(right)
            {
                let lap = (l + r) - 2.0 * c;
                *w = *w * c1 + lap * c2 + c3;
                *xn = c + *w;
            }
            // The last row (C_z) is a pin the pass does not write: carry it over.
            let (cur, next) = (&self.x[end..], &mut self.x_next[end..]);
            next.copy_from_slice(cur);
            std::mem::swap(&mut self.x, &mut self.x_next);
        }
    }

    /// Lengths and winch tension of every lane.
    pub fn lengths(&self) -> [CableLengths; L] {
        let lo = self.layout;
        let row = |r: usize| -> &[f64] { &self.x[r * L..(r + 1) * L] };
        let mut ab = [0.0; L];
        let mut bch = [0.0; L];
        let mut bcv = [0.0; L];
        let mut bc3 = [0.0; L];
        let mut first = [0.0; L];
        for i in 0..lo.n_x - 1 {
            let (x0, x1) = (row(i), row(i + 1));
            let (y0, y1) = (row(lo.n_x + i), row(lo.n_x + i + 1));
            if i < lo.n_ab - 1 {
                for l in 0..L {
                    let dx = x1[l] - x0[l];
                    let dy = y1[l] - y0[l];
                    let d = (dx * dx + dy * dy).sqrt();
                    ab[l] += d;
                    if i == 0 {
                        first[l] = d;
                    }
                }
            } else {
                let j = i - (lo.n_ab - 1);
                let (z0, z1) = (row(lo.b_z() + j), row(lo.b_z() + j + 1));
                for l in 0..L {
                    let dx = x1[l] - x0[l];
                    let dy = y1[l] - y0[l];
                    let dz = z1[l] - z0[l];
                    let hxy2 = dx * dx + dy * dy;
                    bch[l] += hxy2.sqrt();
                    bcv[l] += dz.abs();
                    bc3[l] += (hxy2 + dz * dz).sqrt();
                }
            }
        }
        std::array::from_fn(|l| CableLengths {
            ab: ab[l],
            bc_a: bch[l],
            bc_l: bcv[l],
            bc_3d: bc3[l],
            winch_tension: self.k_spring * first[l],
        })
    }

    /// Surface cable nodes (x, y) of one lane, A first.
    pub fn surface_nodes(&self, lane: usize) -> Vec<[f64; 2]> {
        let lo = self.layout;
        let at = |r: usize| self.x[r * L + lane];
        (0..lo.n_ab).map(|i| [at(i), at(lo.n_x + i)]).collect()
    }

    /// Underwater cable nodes (x, y, z) of one lane, B first.
    pub fn underwater_nodes(&self, lane: usize) -> Vec<[f64; 3]> {
        let lo = self.layout;
        let at = |r: usize| self.x[r * L + lane];
        (0..lo.n_bc)
            .map(|j| {
                let r = lo.n_ab - 1 + j;
                [at(r), at(lo.n_x + r), at(lo.b_z() + j)]
            })
            .collect()
    }

    /// Largest speed of any node coordinate (world units per second) of one lane: how far the
    /// cables are from rest.
    pub fn max_node_speed(&self, lane: usize, substep_s: f64) -> f64 {
        self.w
            .iter()
            .skip(lane)
            .step_by(L)
            .map(|w| w.abs())
            .fold(0.0, f64::max)
            / substep_s
    }
}
