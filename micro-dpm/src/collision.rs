//! The hard-sphere collision model: binary, instantaneous collisions closed
//! by three parameters, normal restitution e, friction μ_f and tangential
//! restitution β0 [T3.15–T3.29, docs/model.md §2.3].
//!
//! For spheres a and b, n = (x_a − x_b)/|x_a − x_b| points from b to a, and
//! the relative velocity at the contact point is
//! v_ab = (v_a − v_b) − (R_a ω_a + R_b ω_b) × n (the study prints R_a twice).
//! With the reduced mass m_ab and the impulse J on a (−J on b):
//!
//! ```text
//! v_a = v_a0 + J/m_a                 v_b = v_b0 − J/m_b
//! ω_a = ω_a0 − (R_a/I_a) n × J       ω_b = ω_b0 − (R_b/I_b) n × J
//! ```
//!
//! (the same sign for both: the contact point is at −R_a n from a and at
//! +R_b n from b, where b feels −J; the study's [T3.19] slips on b). With t
//! the unit vector of the tangential part of v_ab0:
//!
//! ```text
//! J_n = −(1 + e) m_ab (v_ab0 · n)
//! sticking if μ_f J_n ≥ 2/7 (1 + β0) m_ab (v_ab0 · t): J_t = −2/7 (1 + β0) m_ab (v_ab0 · t)
//! else sliding:                                        J_t = −μ_f J_n
//! ```
//!
//! A wall is a sphere of infinite mass at rest (1/m_b = 0, no spin).

use nalgebra::Vector3;

pub type Vec3 = Vector3<f64>;

/// The three parameters of the model.
#[derive(serde::Serialize, serde::Deserialize, Debug, Clone, Copy, PartialEq)]
pub struct Contact {
    /// Normal restitution e ∈ [0, 1].
    pub restitution: f64,
    /// Coulomb friction μ_f ≥ 0.
    pub friction: f64,
    /// Tangential restitution β0 ∈ [−1, 1].
    pub tangential_restitution: f64,
}

impl Contact {
    /// The study's text: e = 0.97, μ_f = 0.3, β0 = 0.1.
    pub const STUDY_TEXT: Contact = Contact {
        restitution: 0.97,
        friction: 0.3,
        tangential_restitution: 0.1,
    };
}

/// What a collision needs of a sphere (and changes).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sphere {
    pub x: Vec3,
    pub v: Vec3,
    pub omega: Vec3,
    pub mass: f64,
    pub radius: f64,
}

impl Sphere {
    /// Moment of inertia of a solid sphere, 2/5 m R².
    pub fn inertia(&self) -> f64 {
        0.4 * self.mass * self.radius * self.radius
    }

    pub fn kinetic_energy(&self) -> f64 {
        0.5 * self.mass * self.v.norm_squared() + 0.5 * self.inertia() * self.omega.norm_squared()
    }
}

/// The impulse on `a` for relative contact velocity `v_ab0`, normal `n` and
/// reduced mass `m_ab`; zero when the spheres separate.
pub fn impulse(c: &Contact, n: &Vec3, v_ab0: &Vec3, m_ab: f64) -> Vec3 {
    let vn = v_ab0.dot(n);
    if vn >= 0.0 {
        return Vec3::zeros();
    }
    let jn = -(1.0 + c.restitution) * m_ab * vn;
    let vt = v_ab0 - n * vn;
    let vt_norm = vt.norm();
    if vt_norm <= 1e-14 * v_ab0.norm() {
        return n * jn;
    }
    let t = vt / vt_norm;
    let stick = 2.0 / 7.0 * (1.0 + c.tangential_restitution) * m_ab * vt_norm;
    let jt = if c.friction * jn >= stick {
        -stick
    } else {
        -c.friction * jn
    };
    n * jn + t * jt
}

/// Collides two touching spheres; returns the impulse on `a`.
pub fn collide(c: &Contact, a: &mut Sphere, b: &mut Sphere) -> Vec3 {
    let n = (a.x - b.x).normalize();
    let v_ab0 = (a.v - b.v) - (a.omega * a.radius + b.omega * b.radius).cross(&n);
    let m_ab = 1.0 / (1.0 / a.mass + 1.0 / b.mass);
    let j = impulse(c, &n, &v_ab0, m_ab);
    let nj = n.cross(&j);
    a.v += j / a.mass;
    b.v -= j / b.mass;
    a.omega -= nj * (a.radius / a.inertia());
    b.omega -= nj * (b.radius / b.inertia());
    j
}

/// Collides a sphere with a wall whose unit normal `n` points from the wall
/// into the domain; returns the impulse on the sphere.
pub fn collide_wall(c: &Contact, a: &mut Sphere, n: &Vec3) -> Vec3 {
    let v_ab0 = a.v - (a.omega * a.radius).cross(n);
    let j = impulse(c, n, &v_ab0, a.mass);
    a.v += j / a.mass;
    a.omega -= n.cross(&j) * (a.radius / a.inertia());
    j
}

/// Relative velocity at the contact point, for the tests and diagnostics.
pub fn contact_velocity(a: &Sphere, b: &Sphere) -> Vec3 {
    let n = (a.x - b.x).normalize();
    (a.v - b.v) - (a.omega * a.radius + b.omega * b.radius).cross(&n)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_pcg::Pcg64;

    fn v3(rng: &mut Pcg64, scale: f64) -> Vec3 {
        Vec3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        ) * scale
    }

    /// `contact.wall = "elastic"`: e = 1 and no friction reflect a sphere
    /// specularly, whatever its spin and tangential speed (β0 has no grip
    /// without friction): normal velocity reversed, the rest kept, and the
    /// kinetic energy with it.
    #[test]
    fn an_elastic_smooth_wall_reflects_specularly() {
        let mut rng = Pcg64::seed_from_u64(5);
        for _ in 0..100 {
            let n = Vec3::new(0.0, 0.0, 1.0);
            let mut a = Sphere {
                x: Vec3::zeros(),
                v: v3(&mut rng, 2.0),
                omega: v3(&mut rng, 300.0),
                mass: 1e-6,
                radius: 1e-3,
            };
            a.v.z = -a.v.z.abs() - 0.01;
            let before = a;
            let c = Contact {
                restitution: 1.0,
                friction: 0.0,
                tangential_restitution: rng.random_range(-1.0..1.0),
            };
            let j = collide_wall(&c, &mut a, &n);
            assert!(
                (a.v.z + before.v.z).abs() < 1e-12,
                "{:?} → {:?}",
                before.v,
                a.v
            );
            assert!((a.v.x - before.v.x).abs() < 1e-12 && (a.v.y - before.v.y).abs() < 1e-12);
            assert!((a.omega - before.omega).norm() < 1e-9 * before.omega.norm().max(1.0));
            assert!((j - n * (2.0 * a.mass * a.v.z)).norm() < 1e-15, "{j:?}");
        }
    }

    /// Two glass spheres of random size touching along a random normal, with
    /// random velocities and spins, approaching.
    fn pair(rng: &mut Pcg64) -> (Sphere, Sphere) {
        let (ra, rb) = (
            rng.random_range(0.5e-3..2e-3),
            rng.random_range(0.5e-3..2e-3),
        );
        let mass = |r: f64| 2500.0 * 4.0 / 3.0 * std::f64::consts::PI * r * r * r;
        let n = v3(rng, 1.0).normalize();
        let xb = v3(rng, 0.01);
        let mut a = Sphere {
            x: xb + n * (ra + rb),
            v: v3(rng, 1.0),
            omega: v3(rng, 300.0),
            mass: mass(ra),
            radius: ra,
        };
        let b = Sphere {
            x: xb,
            v: v3(rng, 1.0),
            omega: v3(rng, 300.0),
            mass: mass(rb),
            radius: rb,
        };
        if (a.v - b.v).dot(&n) > 0.0 {
            a.v -= n * 2.0 * (a.v - b.v).dot(&n);
        }
        (a, b)
    }

    fn contacts(rng: &mut Pcg64) -> Contact {
        Contact {
            restitution: rng.random_range(0.0..=1.0),
            friction: rng.random_range(0.0..0.6),
            tangential_restitution: rng.random_range(-1.0..=1.0),
        }
    }

    /// Angular momentum about a point p: Σ m (x − p) × v + I ω.
    fn angular_momentum(s: &[&Sphere], p: &Vec3) -> Vec3 {
        s.iter()
            .map(|s| (s.x - p).cross(&(s.v * s.mass)) + s.omega * s.inertia())
            .sum()
    }

    #[test]
    fn collisions_keep_momenta_lose_energy_and_obey_t3_21() {
        let mut rng = Pcg64::seed_from_u64(7);
        let (mut sticking, mut sliding) = (0, 0);
        for _ in 0..2000 {
            let c = contacts(&mut rng);
            let (mut a, mut b) = pair(&mut rng);
            let n = (a.x - b.x).normalize();
            let contact = b.x + n * b.radius;
            let p0 = a.v * a.mass + b.v * b.mass;
            let l0 = angular_momentum(&[&a, &b], &contact);
            let e0 = a.kinetic_energy() + b.kinetic_energy();
            let v0 = contact_velocity(&a, &b);
            let j = collide(&c, &mut a, &mut b);
            let m_ab = 1.0 / (1.0 / a.mass + 1.0 / b.mass);
            let scale = p0.norm().max(a.mass * 1.0);
            assert!((a.v * a.mass + b.v * b.mass - p0).norm() < 1e-12 * scale);
            let l1 = angular_momentum(&[&a, &b], &contact);
            assert!(
                (l1 - l0).norm() <= 1e-12 * l0.norm().max(a.mass * 1e-3),
                "{l0} {l1}"
            );
            let e1 = a.kinetic_energy() + b.kinetic_energy();
            assert!(e1 <= e0 * (1.0 + 1e-12), "energy gained: {e0} -> {e1}");
            // [T3.21]: v_ab − v_ab0 = (7J − 5 n (J·n)) / (2 m_ab)
            let dv = contact_velocity(&a, &b) - v0;
            let expect = (j * 7.0 - n * (5.0 * j.dot(&n))) / (2.0 * m_ab);
            assert!(
                (dv - expect).norm() < 1e-9 * expect.norm().max(1e-12),
                "{dv} vs {expect}"
            );
            // normal restitution
            let vn1 = contact_velocity(&a, &b).dot(&n);
            assert!((vn1 + c.restitution * v0.dot(&n)).abs() < 1e-9 * v0.norm());
            let jt = (j - n * j.dot(&n)).norm();
            if jt < c.friction * j.dot(&n) * (1.0 - 1e-9) {
                sticking += 1
            } else {
                sliding += 1
            }
        }
        assert!(
            sticking > 100 && sliding > 100,
            "both regimes: {sticking} sticking, {sliding} sliding"
        );
    }

    /// The outcome from the inputs alone: with v_n0, v_t0 the normal and
    /// tangential contact velocities before, a collision sticks when
    /// μ_f (1 + e) |v_n0| ≥ 2/7 (1 + β0) |v_t0| and then leaves
    /// v_t = −β0 v_t0; otherwise it slides, and the Coulomb limit
    /// |J_t| = μ_f J_n changes v_t by 7/2 μ_f (1 + e) |v_n0| against it.
    #[test]
    fn sticking_and_sliding_give_the_tangential_velocities_of_the_model() {
        let mut rng = Pcg64::seed_from_u64(11);
        let (mut sticking, mut sliding) = (0, 0);
        for _ in 0..4000 {
            let c = contacts(&mut rng);
            let (mut a, mut b) = pair(&mut rng);
            let n = (a.x - b.x).normalize();
            let v0 = contact_velocity(&a, &b);
            let vn0 = v0.dot(&n);
            if vn0 >= 0.0 {
                continue;
            }
            let vt0 = v0 - n * vn0;
            collide(&c, &mut a, &mut b);
            let v1 = contact_velocity(&a, &b);
            let vt1 = v1 - n * v1.dot(&n);
            let limit = c.friction * (1.0 + c.restitution) * vn0.abs();
            let stick = 2.0 / 7.0 * (1.0 + c.tangential_restitution) * vt0.norm();
            let tol = 1e-9 * v0.norm();
            if limit >= stick * (1.0 + 1e-9) {
                sticking += 1;
                let want = -vt0 * c.tangential_restitution;
                assert!((vt1 - want).norm() < tol, "sticking: {vt1} vs {want}");
            } else if limit <= stick * (1.0 - 1e-9) {
                sliding += 1;
                let want = vt0 - vt0.normalize() * (3.5 * limit);
                assert!((vt1 - want).norm() < tol, "sliding: {vt1} vs {want}");
            }
        }
        assert!(
            sticking > 200 && sliding > 200,
            "both regimes: {sticking} sticking, {sliding} sliding"
        );
    }

    #[test]
    fn elastic_frictionless_collisions_keep_energy_and_spin() {
        let mut rng = Pcg64::seed_from_u64(8);
        let c = Contact {
            restitution: 1.0,
            friction: 0.0,
            tangential_restitution: 0.3,
        };
        for _ in 0..500 {
            let (mut a, mut b) = pair(&mut rng);
            let e0 = a.kinetic_energy() + b.kinetic_energy();
            let (wa, wb) = (a.omega, b.omega);
            collide(&c, &mut a, &mut b);
            let e1 = a.kinetic_energy() + b.kinetic_energy();
            assert!((e1 - e0).abs() < 1e-12 * e0, "{e0} vs {e1}");
            // a purely normal impulse exerts no torque (n × J is round-off)
            assert!(
                (a.omega - wa).norm() < 1e-12 * wa.norm()
                    && (b.omega - wb).norm() < 1e-12 * wb.norm()
            );
        }
    }

    #[test]
    fn wall_collisions_reflect_the_normal_velocity_and_lose_energy() {
        let mut rng = Pcg64::seed_from_u64(9);
        for _ in 0..1000 {
            let c = contacts(&mut rng);
            let (mut a, _) = pair(&mut rng);
            let n = Vec3::new(0.0, 0.0, 1.0);
            if a.v.z > 0.0 {
                a.v.z = -a.v.z;
            }
            let e0 = a.kinetic_energy();
            let v0 = a.v - (a.omega * a.radius).cross(&n);
            // angular momentum about the contact point on the wall is kept
            let p = a.x - n * a.radius;
            let l0 = angular_momentum(&[&a], &p);
            let j = collide_wall(&c, &mut a, &n);
            let v1 = a.v - (a.omega * a.radius).cross(&n);
            assert!((v1.dot(&n) + c.restitution * v0.dot(&n)).abs() < 1e-9 * v0.norm());
            assert!(a.kinetic_energy() <= e0 * (1.0 + 1e-12));
            let expect = (j * 7.0 - n * (5.0 * j.dot(&n))) / (2.0 * a.mass);
            assert!(((v1 - v0) - expect).norm() < 1e-9 * expect.norm());
            // the wall's impulse acts at p, so about p only the normal
            // impulse's lever arm is zero and L is kept
            let l1 = angular_momentum(&[&a], &p);
            assert!((l1 - l0).norm() <= 1e-12 * l0.norm().max(a.mass * 1e-3));
        }
    }

    #[test]
    fn separating_spheres_do_not_collide() {
        let mut rng = Pcg64::seed_from_u64(10);
        let (mut a, mut b) = pair(&mut rng);
        let n = (a.x - b.x).normalize();
        a.v += n * 10.0;
        let before = (a, b);
        let j = collide(&Contact::STUDY_TEXT, &mut a, &mut b);
        assert_eq!(j, Vec3::zeros());
        assert_eq!((a, b), before);
    }
}
