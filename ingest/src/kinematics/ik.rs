//! Inverse kinematics of a [`Chain`]: the joint vector whose tip pose is a target pose, for
//! turning a predicted end-effector chunk (slot units: position m, 6D rotation, URDF base
//! frame) back into the joints a joint-space arm is commanded in.
//!
//! Damped least squares with adaptive (Levenberg–Marquardt) damping on the 6D task error
//! `e = [p* − p(q); w · log(R* R(q)ᵀ)]`: the position error (m) and the geodesic rotation error
//! (the axis-angle of the rotation from the current to the target orientation, rad, in the base
//! frame), the rotation weighted by [`IkOptions::rotation_weight`] (m per rad). Each iteration
//! takes the geometric Jacobian `J` (6 × n, base frame) from `k` ([`k::jacobian`] on a
//! [`k::SerialChain`] built from the chain's joint origins and axes), solves
//! `(JᵀWJ + λI) δ = JᵀWe` by Cholesky and clamps `q + δ` into the URDF joint limits; a step
//! that lowers `|e|²` is kept and λ shrinks (÷3), one that does not is dropped and λ grows (×8).
//! The pose of each candidate is the chain's own forward kinematics ([`Chain::pose`], tested
//! against pinocchio), so the residuals reported are those ingest would compute from the
//! returned joints.
//!
//! The solver stops when both residuals are below [`POLISH`] of the tolerances, when no step
//! lowers the error any more (λ above [`MAX_DAMPING`]), or after
//! [`IkOptions::max_iterations`] trial steps. A solution is **converged** when its position
//! residual is at most [`IkOptions::position_tolerance`] (default 1e-4 m) and its rotation
//! residual at most [`IkOptions::rotation_tolerance`] (default 1e-3 rad). Every solution carries
//! its residuals and the flag: an unreachable target (too far, or an orientation a 5-joint arm
//! cannot take) comes back as the nearest pose the solver found, flagged not converged, never as
//! a joint vector presented as exact.
//!
//! Joints are returned both in URDF units (rad, m) and in the dataset's native units (the
//! inverse of [`ArmKinematics::to_urdf`]: unit, sign and offset undone).

use k::nalgebra::{DMatrix, DVector, Isometry3, UnitQuaternion};
use serde::Serialize;
use wamdata_manifests::rotation::{QuatOrder, matrix_to_quat, rot6_to_matrix};

use super::{ArmKinematics, Chain, KinematicsError, KinematicsErrorKind, Motion, Pose};

/// The solver stops refining once both residuals are below this fraction of their tolerances.
pub const POLISH: f64 = 1e-3;

/// Damping above which no step is expected to lower the error: the solver stops (stalled).
pub const MAX_DAMPING: f64 = 1e8;

/// The initial damping λ.
const INITIAL_DAMPING: f64 = 1e-3;

/// The smallest damping λ (keeps the normal equations positive definite at singularities).
const MIN_DAMPING: f64 = 1e-12;

/// Settings of one inverse-kinematics solve.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct IkOptions {
    /// Largest position residual (m) of a converged solution.
    pub position_tolerance: f64,
    /// Largest rotation residual (rad, geodesic) of a converged solution.
    pub rotation_tolerance: f64,
    /// Trial steps at most.
    pub max_iterations: usize,
    /// Weight of the rotation error against the position error (m per rad); the default, the
    /// ratio of the tolerances, makes both tolerances weigh the same.
    pub rotation_weight: f64,
}

impl Default for IkOptions {
    fn default() -> Self {
        IkOptions {
            position_tolerance: 1e-4,
            rotation_tolerance: 1e-3,
            max_iterations: 200,
            rotation_weight: 0.1,
        }
    }
}

/// One solve's result.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct IkSolution {
    /// The joints in the dataset's native units (the entry's components, chain order).
    pub joints: Vec<f64>,
    /// The same joints in URDF units (rad, m).
    pub urdf_joints: Vec<f64>,
    /// `|p* − p(q)|` (m).
    pub position_residual: f64,
    /// The geodesic angle between the target and the reached orientation (rad).
    pub rotation_residual: f64,
    /// Trial steps taken.
    pub iterations: usize,
    /// Both residuals within the tolerances of the [`IkOptions`] it was solved with.
    pub converged: bool,
}

impl IkSolution {
    /// The weighted squared task error, for comparing solutions of one target.
    fn cost(&self, opts: &IkOptions) -> f64 {
        self.position_residual.powi(2) + (opts.rotation_weight * self.rotation_residual).powi(2)
    }

    /// Whether `self` is a better answer than `other`: converged first, then lower error.
    fn better_than(&self, other: &IkSolution, opts: &IkOptions) -> bool {
        match (self.converged, other.converged) {
            (true, false) => true,
            (false, true) => false,
            _ => self.cost(opts) < other.cost(opts),
        }
    }
}

impl Pose {
    /// The pose of 9 slot channels (position, 6D rotation, as [`Pose::to_slots`] writes them);
    /// the 6D rotation is orthonormalised (Gram–Schmidt), as a predicted one need not be.
    pub fn from_slots(slots: &[f64]) -> Result<Pose, KinematicsErrorKind> {
        if slots.len() != 9 {
            return Err(KinematicsErrorKind::BadTarget(format!(
                "{} slot values for a pose of 9",
                slots.len()
            )));
        }
        if !slots.iter().all(|v| v.is_finite()) {
            return Err(KinematicsErrorKind::BadTarget(format!(
                "not finite: {slots:?}"
            )));
        }
        let r: [f64; 6] = std::array::from_fn(|i| slots[3 + i]);
        let rotation =
            rot6_to_matrix(r).map_err(|e| KinematicsErrorKind::BadTarget(e.to_string()))?;
        Ok(Pose {
            position: [slots[0], slots[1], slots[2]],
            rotation,
        })
    }

    /// The rotation as a unit quaternion `[x, y, z, w]`, `w ≥ 0`.
    pub fn quaternion_xyzw(&self) -> [f64; 4] {
        matrix_to_quat(&self.rotation, QuatOrder::Xyzw)
    }

    fn isometry(&self) -> Isometry3<f64> {
        let m = k::nalgebra::Matrix3::from_fn(|r, c| self.rotation[r][c]);
        let rot = k::nalgebra::Rotation3::from_matrix_unchecked(m);
        Isometry3::from_parts(
            k::nalgebra::Translation3::new(self.position[0], self.position[1], self.position[2]),
            UnitQuaternion::from_rotation_matrix(&rot),
        )
    }
}

/// The inverse kinematics of one `[[kinematics]]` entry: its chain as a `k` serial chain for the
/// Jacobian, and the native ↔ URDF joint conversion. Not shared between threads (`k` keeps the
/// joint positions in its nodes); build one per thread, it is cheap.
pub struct IkSolver {
    arm: ArmKinematics,
    serial: k::SerialChain<f64>,
    /// Per joint `(lower, upper)`, infinite for a continuous joint.
    limits: Vec<(f64, f64)>,
}

impl std::fmt::Debug for IkSolver {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("IkSolver")
            .field("file", &self.arm.chain().file())
            .field("base_link", &self.arm.chain().base_link())
            .field("tip_link", &self.arm.chain().tip_link())
            .finish()
    }
}

/// The chain's movable joints and its tool frame as `k` nodes, base to tip (the same origins
/// and axes `k` gave the chain when it was built from the URDF).
fn serial_chain(chain: &Chain) -> k::SerialChain<f64> {
    let mut nodes: Vec<k::Node<f64>> = Vec::with_capacity(chain.steps.len() + 1);
    for (j, s) in chain.joints.iter().zip(&chain.steps) {
        let joint_type = match &s.motion {
            Motion::Revolute(axis) => k::JointType::Rotational { axis: *axis },
            Motion::Prismatic(axis) => k::JointType::Linear { axis: *axis },
        };
        nodes.push(
            k::NodeBuilder::new()
                .name(&j.name)
                .origin(s.origin)
                .joint_type(joint_type)
                .into_node(),
        );
    }
    nodes.push(
        k::NodeBuilder::new()
            .name(&chain.tip_link)
            .origin(chain.tail)
            .joint_type(k::JointType::Fixed)
            .into_node(),
    );
    for w in nodes.windows(2) {
        w[1].set_parent(&w[0]);
    }
    k::SerialChain::new_unchecked(k::Chain::from_nodes(nodes))
}

impl IkSolver {
    /// The solver of a built entry.
    pub fn new(arm: &ArmKinematics) -> IkSolver {
        let chain = arm.chain();
        let limits = chain
            .joints()
            .iter()
            .map(|j| j.limits.unwrap_or((f64::NEG_INFINITY, f64::INFINITY)))
            .collect();
        IkSolver {
            serial: serial_chain(chain),
            arm: arm.clone(),
            limits,
        }
    }

    /// The entry it solves for.
    pub fn arm(&self) -> &ArmKinematics {
        &self.arm
    }

    fn err(&self, kind: KinematicsErrorKind) -> KinematicsError {
        KinematicsError {
            file: self.arm.chain().file().to_string(),
            kind,
        }
    }

    fn clamp(&self, q: &mut [f64]) {
        for (v, &(lo, hi)) in q.iter_mut().zip(&self.limits) {
            *v = v.clamp(lo, hi);
        }
    }

    /// The deterministic seeds (URDF units): the zero configuration (clamped into the limits),
    /// the limit midpoints, every joint at a quarter and at three quarters of its range, and
    /// the two alternations of those (joints 0, 2, 4 at a quarter and 1, 3 at three quarters,
    /// and the reverse); a continuous joint takes −π/2, 0, π/2 for a quarter, half and three
    /// quarters. Duplicates are dropped.
    pub fn seeds(&self) -> Vec<Vec<f64>> {
        // Joint i at fraction f(i) of its range.
        let at = |f: &dyn Fn(usize) -> f64| -> Vec<f64> {
            self.limits
                .iter()
                .enumerate()
                .map(|(i, &(lo, hi))| {
                    let f = f(i);
                    if lo.is_finite() && hi.is_finite() {
                        lo + f * (hi - lo)
                    } else {
                        (f - 0.5) * std::f64::consts::PI
                    }
                })
                .collect()
        };
        let mut zero = vec![0.0; self.limits.len()];
        self.clamp(&mut zero);
        let mut out: Vec<Vec<f64>> = Vec::new();
        let alt = |a: f64, b: f64| move |i: usize| if i.is_multiple_of(2) { a } else { b };
        for s in [
            zero,
            at(&|_| 0.5),
            at(&|_| 0.25),
            at(&|_| 0.75),
            at(&alt(0.25, 0.75)),
            at(&alt(0.75, 0.25)),
        ] {
            if !out.contains(&s) {
                out.push(s);
            }
        }
        out
    }

    /// The 6D task error at `t` (position; weighted rotation vector), and both residuals.
    fn task_error(&self, target: &Isometry3<f64>, q: &[f64], w: f64) -> (DVector<f64>, f64, f64) {
        let t = self.arm.chain().transform(q);
        let dp = target.translation.vector - t.translation.vector;
        let dr = (target.rotation * t.rotation.inverse()).scaled_axis();
        let e = DVector::from_column_slice(&[dp[0], dp[1], dp[2], w * dr[0], w * dr[1], w * dr[2]]);
        (e, dp.norm(), dr.norm())
    }

    /// The geometric Jacobian at `q` (URDF units): 6 × dof, rows the tip's linear then angular
    /// velocity in the base frame per unit joint velocity, from [`k::jacobian`].
    pub fn jacobian(&self, q: &[f64]) -> Result<DMatrix<f64>, KinematicsError> {
        let n = self.arm.chain().dof();
        if q.len() != n {
            return Err(self.err(KinematicsErrorKind::Dof {
                expected: n,
                got: q.len(),
            }));
        }
        self.serial.set_joint_positions_unchecked(q);
        Ok(k::jacobian(&self.serial))
    }

    /// Solves for `target` from the seed `seed` (URDF units, clamped into the limits first).
    pub fn solve_urdf(
        &self,
        target: &Pose,
        seed: &[f64],
        opts: &IkOptions,
    ) -> Result<IkSolution, KinematicsError> {
        let n = self.arm.chain().dof();
        if seed.len() != n {
            return Err(self.err(KinematicsErrorKind::Dof {
                expected: n,
                got: seed.len(),
            }));
        }
        let finite = target.position.iter().all(|v| v.is_finite())
            && target.rotation.iter().flatten().all(|v| v.is_finite());
        if !finite || !seed.iter().all(|v| v.is_finite()) {
            return Err(self.err(KinematicsErrorKind::BadTarget(format!(
                "a non-finite target or seed (position {:?}, seed {seed:?})",
                target.position
            ))));
        }
        let goal = target.isometry();
        let w = opts.rotation_weight;
        let mut q = seed.to_vec();
        self.clamp(&mut q);
        let (mut e, mut pr, mut rr) = self.task_error(&goal, &q, w);
        let mut cost = e.norm_squared();
        let mut lambda = INITIAL_DAMPING;
        let mut iterations = 0;
        let (stop_p, stop_r) = (
            POLISH * opts.position_tolerance,
            POLISH * opts.rotation_tolerance,
        );
        let mut cand = vec![0.0; n];
        while iterations < opts.max_iterations && !(pr <= stop_p && rr <= stop_r) {
            let mut j = self.jacobian(&q)?;
            for r in 3..6 {
                j.row_mut(r).scale_mut(w);
            }
            let jt = j.transpose();
            let jtj = &jt * &j;
            let g = &jt * &e;
            // Levenberg–Marquardt: retry the step with more damping until it lowers the error.
            let mut improved = false;
            while iterations < opts.max_iterations && lambda <= MAX_DAMPING {
                iterations += 1;
                let a = &jtj + DMatrix::<f64>::identity(n, n) * lambda;
                let Some(chol) = a.cholesky() else {
                    lambda *= 8.0;
                    continue;
                };
                let delta = chol.solve(&g);
                for ((c, &v), d) in cand.iter_mut().zip(&q).zip(delta.iter()) {
                    *c = v + d;
                }
                self.clamp(&mut cand);
                let (e2, pr2, rr2) = self.task_error(&goal, &cand, w);
                let cost2 = e2.norm_squared();
                if cost2 < cost {
                    q.copy_from_slice(&cand);
                    (e, pr, rr, cost) = (e2, pr2, rr2, cost2);
                    lambda = (lambda / 3.0).max(MIN_DAMPING);
                    improved = true;
                    break;
                }
                lambda *= 8.0;
            }
            if !improved {
                break;
            }
        }
        let mut joints = vec![0.0; n];
        self.arm.to_native(&q, &mut joints);
        Ok(IkSolution {
            joints,
            urdf_joints: q,
            position_residual: pr,
            rotation_residual: rr,
            iterations,
            converged: pr <= opts.position_tolerance && rr <= opts.rotation_tolerance,
        })
    }

    /// [`solve_urdf`](Self::solve_urdf) with the seed in the dataset's native units.
    pub fn solve(
        &self,
        target: &Pose,
        seed_native: &[f64],
        opts: &IkOptions,
    ) -> Result<IkSolution, KinematicsError> {
        let n = self.arm.chain().dof();
        if seed_native.len() != n {
            return Err(self.err(KinematicsErrorKind::Dof {
                expected: n,
                got: seed_native.len(),
            }));
        }
        let mut q = vec![0.0; n];
        self.arm.to_urdf(seed_native, &mut q);
        self.solve_urdf(target, &q, opts)
    }

    /// Solves from each of [`seeds`](Self::seeds) in turn and returns the first solution whose
    /// residuals are below [`POLISH`] of the tolerances, else the best one (converged before
    /// not converged, then the smaller error): a solve that stalls within the tolerances on
    /// another branch of a 5-joint arm's pose manifold does not hide an exact solution from a
    /// later seed.
    pub fn solve_from_seeds(
        &self,
        target: &Pose,
        opts: &IkOptions,
    ) -> Result<IkSolution, KinematicsError> {
        self.best_of(target, &[], opts)
    }

    /// The first polished solve from `first` and then the deterministic seeds, else the best.
    fn best_of(
        &self,
        target: &Pose,
        first: &[f64],
        opts: &IkOptions,
    ) -> Result<IkSolution, KinematicsError> {
        let mut best: Option<IkSolution> = None;
        let mut seeds = self.seeds();
        if !first.is_empty() {
            seeds.insert(0, first.to_vec());
        }
        for s in &seeds {
            let sol = self.solve_urdf(target, s, opts)?;
            if sol.position_residual <= POLISH * opts.position_tolerance
                && sol.rotation_residual <= POLISH * opts.rotation_tolerance
            {
                return Ok(sol);
            }
            if best.as_ref().is_none_or(|b| sol.better_than(b, opts)) {
                best = Some(sol);
            }
        }
        Ok(best.expect("at least one seed"))
    }

    /// The joints of a chunk of target poses: `state` (the window's state pose, when known)
    /// is solved first from the deterministic seeds, then each step from the last converged
    /// solution before it (the state's for step 0; step 0 from the deterministic seeds when
    /// there is no state); a step that does not converge from there is solved again from the
    /// deterministic seeds and the better answer kept. A `None` step (its slots masked) stays
    /// `None`.
    pub fn solve_chunk(
        &self,
        state: Option<&Pose>,
        steps: &[Option<Pose>],
        opts: &IkOptions,
    ) -> Result<ChunkIk, KinematicsError> {
        let state = state.map(|p| self.solve_from_seeds(p, opts)).transpose()?;
        let mut prev: Option<Vec<f64>> = state.as_ref().map(|s| s.urdf_joints.clone());
        let mut out = Vec::with_capacity(steps.len());
        for p in steps {
            let Some(p) = p else {
                out.push(None);
                continue;
            };
            let sol = match &prev {
                Some(seed) => self.best_of(p, seed, opts)?,
                None => self.solve_from_seeds(p, opts)?,
            };
            // A step that did not converge seeds nothing: the next starts from the last
            // converged solution, so one bad step does not push the march onto another branch.
            if sol.converged || prev.is_none() {
                prev = Some(sol.urdf_joints.clone());
            }
            out.push(Some(sol));
        }
        Ok(ChunkIk::new(state, out, *opts))
    }
}

/// The inverse kinematics of a chunk ([`IkSolver::solve_chunk`]).
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ChunkIk {
    /// The solve of the window's state pose (the chunk's seed), when the state was known.
    pub state: Option<IkSolution>,
    /// Per chunk step; `None` where the step's pose slots are masked.
    pub steps: Vec<Option<IkSolution>>,
    /// The largest position residual over the solved steps (m).
    pub max_position_residual: f64,
    /// The largest rotation residual over the solved steps (rad).
    pub max_rotation_residual: f64,
    /// Solved steps.
    pub n_solved: usize,
    /// Converged steps.
    pub n_converged: usize,
    /// The options it was solved with (the tolerances).
    pub options: IkOptions,
}

impl ChunkIk {
    fn new(state: Option<IkSolution>, steps: Vec<Option<IkSolution>>, options: IkOptions) -> Self {
        let solved = || steps.iter().flatten();
        ChunkIk {
            max_position_residual: solved().map(|s| s.position_residual).fold(0.0, f64::max),
            max_rotation_residual: solved().map(|s| s.rotation_residual).fold(0.0, f64::max),
            n_solved: solved().count(),
            n_converged: solved().filter(|s| s.converged).count(),
            state,
            steps,
            options,
        }
    }

    /// Every solved step converged.
    pub fn all_converged(&self) -> bool {
        self.n_converged == self.n_solved
    }
}
