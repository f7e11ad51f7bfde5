//! A small tf buffer: the latest transform to each frame from its parent, from `/tf` and
//! `/tf_static`, and the chain that composes them (map ← odom ← base_link on a GMapping robot).
//!
//! Only the newest transform per frame is kept: tapmap asks where the robot is now, not where it
//! was, so tf's time travel (interpolation over a cache) is not needed.

use std::collections::HashMap;

/// A rigid transform `parent ← child`: a point `p` in the child frame is `rotation * p +
/// translation` in the parent frame. The rotation is a unit quaternion `[x, y, z, w]`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transform3 {
    pub translation: [f64; 3],
    pub rotation: [f64; 4],
}

impl Transform3 {
    pub const IDENTITY: Self = Self {
        translation: [0.0; 3],
        rotation: [0.0, 0.0, 0.0, 1.0],
    };

    /// A planar transform: translation `(x, y)` and a rotation of `yaw_rad` about z.
    pub fn planar(x_m: f64, y_m: f64, yaw_rad: f64) -> Self {
        let half = yaw_rad / 2.0;
        Self {
            translation: [x_m, y_m, 0.0],
            rotation: [0.0, 0.0, half.sin(), half.cos()],
        }
    }

    /// The transform with its quaternion normalised; `None` when it is not finite or has no
    /// length (a message nobody filled in).
    pub fn normalised(self) -> Option<Self> {
        let [x, y, z, w] = self.rotation;
        let norm = (x * x + y * y + z * z + w * w).sqrt();
        let finite = self.translation.iter().all(|v| v.is_finite()) && norm.is_finite();
        if !finite || norm < 1e-9 {
            return None;
        }
        Some(Self {
            translation: self.translation,
            rotation: [x / norm, y / norm, z / norm, w / norm],
        })
    }

    /// `self * child`: with `self` = a ← b and `child` = b ← c, the transform a ← c.
    pub fn compose(&self, child: &Self) -> Self {
        let rotated = rotate(self.rotation, child.translation);
        Self {
            translation: [
                self.translation[0] + rotated[0],
                self.translation[1] + rotated[1],
                self.translation[2] + rotated[2],
            ],
            rotation: multiply(self.rotation, child.rotation),
        }
    }

    /// Applies the transform to a point of the child frame.
    pub fn apply(&self, point: [f64; 3]) -> [f64; 3] {
        let rotated = rotate(self.rotation, point);
        [
            rotated[0] + self.translation[0],
            rotated[1] + self.translation[1],
            rotated[2] + self.translation[2],
        ]
    }

    /// Rotation about z (REP-103: counter-clockwise seen from above), in (-π, π].
    pub fn yaw_rad(&self) -> f64 {
        let [x, y, z, w] = self.rotation;
        (2.0 * (w * z + x * y)).atan2(1.0 - 2.0 * (y * y + z * z))
    }

    /// How far the child's z axis leans from the parent's, radians: a planar robot's should
    /// be about zero.
    pub fn tilt_rad(&self) -> f64 {
        let z_axis = rotate(self.rotation, [0.0, 0.0, 1.0]);
        z_axis[2].clamp(-1.0, 1.0).acos()
    }
}

fn multiply(a: [f64; 4], b: [f64; 4]) -> [f64; 4] {
    let [ax, ay, az, aw] = a;
    let [bx, by, bz, bw] = b;
    [
        aw * bx + ax * bw + ay * bz - az * by,
        aw * by - ax * bz + ay * bw + az * bx,
        aw * bz + ax * by - ay * bx + az * bw,
        aw * bw - ax * bx - ay * by - az * bz,
    ]
}

/// `q * v * q⁻¹` for a unit quaternion.
fn rotate(q: [f64; 4], v: [f64; 3]) -> [f64; 3] {
    let [x, y, z, w] = q;
    // t = 2 (q_xyz × v); v' = v + w t + q_xyz × t
    let t = [
        2.0 * (y * v[2] - z * v[1]),
        2.0 * (z * v[0] - x * v[2]),
        2.0 * (x * v[1] - y * v[0]),
    ];
    [
        v[0] + w * t[0] + (y * t[2] - z * t[1]),
        v[1] + w * t[1] + (z * t[0] - x * t[2]),
        v[2] + w * t[2] + (x * t[1] - y * t[0]),
    ]
}

/// A frame name as tf2 compares it: without a leading slash (tf1 wrote "/map").
pub fn frame_name(name: &str) -> &str {
    name.trim_start_matches('/')
}

#[derive(Debug, Clone)]
struct Edge {
    parent: String,
    parent_from_child: Transform3,
    stamp_ns: u64,
}

#[derive(Debug, thiserror::Error, PartialEq)]
pub enum LookupError {
    #[error("no transform to frame {0:?} has arrived")]
    Unknown(String),
    #[error("frame {from:?} does not lead to {to:?} (its chain ends at {ends_at:?})")]
    NotConnected {
        from: String,
        to: String,
        ends_at: String,
    },
    #[error("the tf tree has a loop through {0:?}")]
    Loop(String),
}

/// A composed transform and the oldest stamp among the links it was made from.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Lookup {
    pub target_from_source: Transform3,
    pub stamp_ns: u64,
}

/// The newest transform into each frame from its parent.
#[derive(Debug, Default)]
pub struct TfBuffer {
    edges: HashMap<String, Edge>,
}

/// The longest chain looked through before the tree is called a loop.
const MAX_DEPTH: usize = 64;

impl TfBuffer {
    /// Records `parent ← child`; a frame has one parent, so a newer transform replaces it.
    /// Returns false (and keeps nothing) when the transform is not a valid rigid one or names a
    /// frame its own parent.
    pub fn insert(
        &mut self,
        parent: &str,
        child: &str,
        parent_from_child: Transform3,
        stamp_ns: u64,
    ) -> bool {
        let (parent, child) = (frame_name(parent), frame_name(child));
        let Some(parent_from_child) = parent_from_child.normalised() else {
            return false;
        };
        if parent == child || parent.is_empty() || child.is_empty() {
            return false;
        }
        self.edges.insert(
            child.to_string(),
            Edge {
                parent: parent.to_string(),
                parent_from_child,
                stamp_ns,
            },
        );
        true
    }

    /// `target ← source`, composed along the chain of parents from `source` up to `target`.
    /// (The robot's frames form a path from base_link up to map; a lookup between siblings is
    /// not needed here and is refused as not connected.)
    pub fn lookup(&self, target: &str, source: &str) -> Result<Lookup, LookupError> {
        let (target, source) = (frame_name(target), frame_name(source));
        let mut frame = source;
        // Built from the source upwards: after each step it is `frame ← source`.
        let mut frame_from_source = Transform3::IDENTITY;
        let mut oldest = u64::MAX;
        for _ in 0..MAX_DEPTH {
            if frame == target {
                return Ok(Lookup {
                    target_from_source: frame_from_source,
                    stamp_ns: if oldest == u64::MAX { 0 } else { oldest },
                });
            }
            let Some(edge) = self.edges.get(frame) else {
                return Err(if frame == source {
                    LookupError::Unknown(source.to_string())
                } else {
                    LookupError::NotConnected {
                        from: source.to_string(),
                        to: target.to_string(),
                        ends_at: frame.to_string(),
                    }
                });
            };
            frame_from_source = edge.parent_from_child.compose(&frame_from_source);
            oldest = oldest.min(edge.stamp_ns);
            frame = &edge.parent;
        }
        Err(LookupError::Loop(source.to_string()))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    #[test]
    fn planar_chain_composes_like_se2() {
        let mut tf = TfBuffer::default();
        // map ← odom: 1 m along x, turned 90°; odom ← base_link: 2 m along odom's x, turned 45°.
        assert!(tf.insert(
            "map",
            "odom",
            Transform3::planar(1.0, 0.0, std::f64::consts::FRAC_PI_2),
            10
        ));
        assert!(tf.insert(
            "/odom",
            "base_link",
            Transform3::planar(2.0, 0.0, std::f64::consts::FRAC_PI_4),
            20
        ));
        let found = tf.lookup("map", "base_link").expect("chain");
        let t = found.target_from_source;
        assert!(close(t.translation[0], 1.0) && close(t.translation[1], 2.0));
        assert!(close(t.yaw_rad(), 3.0 * std::f64::consts::FRAC_PI_4));
        assert_eq!(found.stamp_ns, 10);
    }

    #[test]
    fn a_point_goes_through_the_chain() {
        let a_from_b = Transform3::planar(0.5, -0.25, 0.3);
        let b_from_c = Transform3::planar(-1.0, 2.0, -1.1);
        let p = [0.7, 0.2, 0.0];
        let direct = a_from_b.compose(&b_from_c).apply(p);
        let stepwise = a_from_b.apply(b_from_c.apply(p));
        for i in 0..3 {
            assert!(close(direct[i], stepwise[i]));
        }
    }

    #[test]
    fn errors_name_what_is_missing() {
        let mut tf = TfBuffer::default();
        assert_eq!(
            tf.lookup("map", "base_link"),
            Err(LookupError::Unknown("base_link".into()))
        );
        tf.insert("odom", "base_link", Transform3::IDENTITY, 1);
        assert!(matches!(
            tf.lookup("map", "base_link"),
            Err(LookupError::NotConnected { ends_at, .. }) if ends_at == "odom"
        ));
        tf.insert("base_link", "odom", Transform3::IDENTITY, 1);
        assert_eq!(
            tf.lookup("map", "base_link"),
            Err(LookupError::Loop("base_link".into()))
        );
    }

    #[test]
    fn invalid_transforms_are_refused() {
        let mut tf = TfBuffer::default();
        let zero = Transform3 {
            translation: [0.0; 3],
            rotation: [0.0; 4],
        };
        assert!(!tf.insert("map", "odom", zero, 1));
        let nan = Transform3 {
            translation: [f64::NAN, 0.0, 0.0],
            rotation: [0.0, 0.0, 0.0, 1.0],
        };
        assert!(!tf.insert("map", "odom", nan, 1));
        assert!(!tf.insert("map", "map", Transform3::IDENTITY, 1));
        // An unnormalised quaternion is normalised, as tf2 does.
        let scaled = Transform3 {
            translation: [0.0; 3],
            rotation: [0.0, 0.0, 0.0, 2.0],
        };
        assert!(tf.insert("map", "odom", scaled, 1));
        assert!(close(
            tf.lookup("map", "odom")
                .expect("edge")
                .target_from_source
                .rotation[3],
            1.0
        ));
    }

    #[test]
    fn tilt_of_a_rolled_frame() {
        let half = 0.1_f64 / 2.0;
        let rolled = Transform3 {
            translation: [0.0; 3],
            rotation: [half.sin(), 0.0, 0.0, half.cos()],
        };
        assert!(close(rolled.tilt_rad(), 0.1));
        assert!(close(Transform3::planar(1.0, 2.0, 3.0).tilt_rad(), 0.0));
    }
}
