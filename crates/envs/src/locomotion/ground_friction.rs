//! Coulomb friction between the robot's capsules and the ground, solved by us around each
//! rapier step (`docs/envs.md` §6).
//!
//! rapier 0.36 carries almost no friction on contacts of a multibody's hinged links (the friction
//! impulse it reports barely changes the robot's momentum), so the capsules and the ground have
//! friction 0 there and rapier solves the contacts' normal impulses (and the joint limits)
//! alone. Before each rapier step this module takes every active capsule–ground contact point
//! with the normal impulse `λₙ` rapier gave it in the previous step, predicts the point's slip
//! velocity along x at the end of the coming step (the robots are planar: the contact velocity
//! along y is zero) as the current velocity plus the previous step's velocity change `Δq̇` (what
//! gravity, the motors, the springs, the limits and the normal impulses did), and applies the
//! friction impulses `λₜ` that stop that slip within the Coulomb bound `|λₜ| ≤ μ λₙ` (μ the
//! larger of the capsule's and the ground's coefficient, as MuJoCo combines them):
//!
//! ```text
//! Jₜ = eₓᵀ (J_v − [r]× J_ω)          the contact point's x velocity row (r: point − link CoM)
//! M  = Σ m J_vᵀ J_v + J_ωᵀ I J_ω + diag(armature)
//! A  = Jₜ M⁻¹ Jₜᵀ,  vₜ = Jₜ (q̇ + Δq̇)
//! projected Gauss–Seidel: λᵢ ← clip(λᵢ − (vₜ + A λ)ᵢ / Aᵢᵢ, ±μᵢ λₙ,ᵢ)
//! q̇ ← q̇ + M⁻¹ Jₜᵀ λ                   then rapier integrates the step
//! ```
//!
//! Applied before the step, the friction acts on the velocity the positions are integrated with:
//! a contact at rest stays at rest instead of creeping by one step's slip per step. The impulses
//! are external: the robot's momentum changes by exactly `Σ λₜ` in x.

use nalgebra::{Cholesky, DMatrix, DVector};
use rapier3d::prelude::*;

/// Gauss–Seidel sweeps over the contact points (a handful of points: converged well before).
const SWEEPS: usize = 30;

/// One capsule collider that can touch the ground.
#[derive(Debug, Clone, Copy)]
pub(crate) struct FrictionGeom {
    /// The collider.
    pub collider: ColliderHandle,
    /// Its link's index in the model.
    pub link: usize,
    /// The combined friction coefficient with the ground.
    pub mu: f64,
}

/// A link's mass properties as the friction solve needs them.
#[derive(Debug, Clone, Copy)]
pub(crate) struct LinkInertia {
    /// Mass (kg).
    pub mass: f64,
    /// Centre of mass in the link frame (m).
    pub com: [f32; 3],
    /// Principal inertia in the link frame (kg·m²).
    pub inertia: [f64; 3],
}

/// The friction solver's scratch, reused every step.
pub(crate) struct GroundFriction {
    geoms: Vec<FrictionGeom>,
    ground: ColliderHandle,
    links: Vec<LinkInertia>,
    /// Per contact: its row `Jₜ` (length `n`).
    rows: Vec<f64>,
    /// Per contact: `M⁻¹ Jₜᵀ` (length `n`).
    response: Vec<f64>,
    /// Per contact: the Coulomb bound `μ λₙ`.
    bounds: Vec<f64>,
    /// Per contact: `vₜ`.
    slip: Vec<f64>,
    /// Per contact: `λₜ`.
    impulses: Vec<f64>,
    /// `A`, row-major `k × k`.
    delassus: Vec<f64>,
    mass: Option<DMatrix<f64>>,
    column: DVector<f64>,
    /// `q̇` after the friction, before the rapier step.
    before: Vec<f64>,
    /// The last rapier step's velocity change `Δq̇` (zero after a reset).
    change: Vec<f64>,
}

impl GroundFriction {
    /// A solver for `geoms` against the `ground` collider, with the links' inertias.
    pub fn new(geoms: Vec<FrictionGeom>, ground: ColliderHandle, links: Vec<LinkInertia>) -> Self {
        GroundFriction {
            geoms,
            ground,
            links,
            rows: Vec::new(),
            response: Vec::new(),
            bounds: Vec::new(),
            slip: Vec::new(),
            impulses: Vec::new(),
            delassus: Vec::new(),
            mass: None,
            column: DVector::zeros(0),
            before: Vec::new(),
            change: Vec::new(),
        }
    }

    /// `(Σ λₜ, Σ μ λₙ)` of the last [`Self::apply`]: the x momentum its impulses added and the
    /// largest it could add.
    pub fn last_impulse(&self) -> (f64, f64) {
        (self.impulses.iter().sum(), self.bounds.iter().sum())
    }

    /// Forgets the last step's velocity change (the robot was reset).
    pub fn reset(&mut self) {
        self.change.clear();
    }

    /// Records the velocity change of the rapier step just taken (after [`Self::apply`]).
    pub fn record_step(&mut self, mb: &Multibody) {
        let after = mb.generalized_velocity();
        self.change.clear();
        self.change.extend(
            after
                .iter()
                .zip(&self.before)
                .map(|(&a, &b)| f64::from(a) - b),
        );
    }

    /// Applies, before a rapier step, the friction impulses of the contacts the last step left
    /// in `narrow_phase` to the multibody `mb` whose link `i` is `link_ids[i]`.
    pub fn apply(
        &mut self,
        narrow_phase: &NarrowPhase,
        colliders: &ColliderSet,
        mb: &mut Multibody,
        link_ids: &[usize],
    ) {
        let n = mb.ndofs();
        self.before.clear();
        self.before
            .extend(mb.generalized_velocity().iter().map(|&v| f64::from(v)));
        if self.change.len() != n {
            self.change.clear();
            self.change.resize(n, 0.0);
        }
        self.rows.clear();
        self.bounds.clear();
        for g in &self.geoms {
            let Some(pair) = narrow_phase.contact_pair(g.collider, self.ground) else {
                continue;
            };
            let first = pair.collider1 == g.collider;
            let pose = colliders[g.collider].position();
            for manifold in pair.manifolds() {
                for point in &manifold.points {
                    let normal = point.data.impulse;
                    if normal <= 0.0 {
                        continue;
                    }
                    let local = if first {
                        point.local_p1
                    } else {
                        point.local_p2
                    };
                    let world = pose * local;
                    let link = mb.link(link_ids[g.link]).expect("link id is valid");
                    let com = link.local_to_world() * Vector::from_array(self.links[g.link].com);
                    let r = world - com;
                    let jac = mb.body_jacobian(link_ids[g.link]);
                    // (v + ω × r)ₓ = vₓ + ω_y r_z − ω_z r_y.
                    for c in 0..n {
                        let row = jac[(0, c)] + r.z * jac[(4, c)] - r.y * jac[(5, c)];
                        self.rows.push(f64::from(row));
                    }
                    self.bounds.push(g.mu * f64::from(normal));
                }
            }
        }
        let k = self.bounds.len();
        self.impulses.clear();
        if k == 0 {
            return;
        }
        self.build_mass(mb, link_ids);
        let Some(chol) = self.mass.take().and_then(Cholesky::new) else {
            return;
        };
        self.response.clear();
        if self.column.len() != n {
            self.column = DVector::zeros(n);
        }
        for i in 0..k {
            self.column
                .as_mut_slice()
                .copy_from_slice(&self.rows[i * n..(i + 1) * n]);
            chol.solve_mut(&mut self.column);
            self.response.extend_from_slice(self.column.as_slice());
        }
        self.mass = Some(chol.unpack());
        self.slip.clear();
        for i in 0..k {
            let predicted = self.before.iter().zip(&self.change).map(|(v, d)| v + d);
            self.slip
                .push(dot(&self.rows[i * n..(i + 1) * n], predicted));
        }
        self.delassus.clear();
        for i in 0..k {
            for j in 0..k {
                let a = dot(
                    &self.rows[i * n..(i + 1) * n],
                    self.response[j * n..(j + 1) * n].iter().copied(),
                );
                self.delassus.push(a);
            }
        }
        self.impulses.resize(k, 0.0);
        for _ in 0..SWEEPS {
            for i in 0..k {
                let aii = self.delassus[i * k + i];
                if aii <= 0.0 {
                    continue;
                }
                let v = self.slip[i]
                    + dot(
                        &self.delassus[i * k..(i + 1) * k],
                        self.impulses.iter().copied(),
                    );
                let b = self.bounds[i];
                self.impulses[i] = (self.impulses[i] - v / aii).clamp(-b, b);
            }
        }
        for i in 0..k {
            let l = self.impulses[i];
            for c in 0..n {
                self.before[c] += l * self.response[i * n + c];
            }
        }
        let mut qdot = mb.generalized_velocity_mut();
        for c in 0..n {
            qdot[c] = self.before[c] as f32;
        }
    }

    /// `M = Σ m J_vᵀ J_v + J_ωᵀ I_world J_ω + diag(armature)` of the current configuration.
    fn build_mass(&mut self, mb: &Multibody, link_ids: &[usize]) {
        let n = mb.ndofs();
        let mut m = match self.mass.take() {
            Some(m) if m.nrows() == n => m,
            _ => DMatrix::zeros(n, n),
        };
        m.fill(0.0);
        for (li, &id) in self.links.iter().zip(link_ids) {
            let jac = mb.body_jacobian(id);
            let rot = mb
                .link(id)
                .expect("link id is valid")
                .local_to_world()
                .rotation;
            // World inertia R diag(I) Rᵀ.
            let mut inertia = [[0.0f64; 3]; 3];
            let axes = [rot * Vector::X, rot * Vector::Y, rot * Vector::Z];
            for (p, axis) in axes.iter().enumerate() {
                let a = [f64::from(axis.x), f64::from(axis.y), f64::from(axis.z)];
                for r in 0..3 {
                    for c in 0..3 {
                        inertia[r][c] += li.inertia[p] * a[r] * a[c];
                    }
                }
            }
            for a in 0..n {
                for b in a..n {
                    let mut s = 0.0;
                    for r in 0..3 {
                        s += li.mass * f64::from(jac[(r, a)]) * f64::from(jac[(r, b)]);
                        for c in 0..3 {
                            s += f64::from(jac[(3 + r, a)])
                                * inertia[r][c]
                                * f64::from(jac[(3 + c, b)]);
                        }
                    }
                    m[(a, b)] += s;
                }
            }
        }
        for a in 0..n {
            m[(a, a)] += f64::from(mb.armature()[a]);
            for b in 0..a {
                m[(a, b)] = m[(b, a)];
            }
        }
        self.mass = Some(m);
    }
}

fn dot(a: &[f64], b: impl Iterator<Item = f64>) -> f64 {
    a.iter().zip(b).map(|(x, y)| x * y).sum()
}
