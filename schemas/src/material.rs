use serde::{Deserialize, Serialize};

use crate::{
    codec::{Message, MessageKind},
    InvalidMessage, Point2, TapContext, TapId,
};

/// A class a model can hear: one of the paper's eight (seven materials and the empty tap), or
/// any other name a model was trained with (`ceramic`, `marble`, ...).
///
/// It is a small copyable handle into a process-wide table of class names: the paper's eight are
/// always its first entries, in [`Material::ALL`] order, and other names are added the first time
/// they are seen (at most [`Material::MAX_CLASSES`] names in all, so a peer cannot grow the table
/// without bound). On the wire and in files a class travels as its name, so two processes that
/// met the names in a different order still agree.
#[derive(Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct Material(u16);

/// Why a string is not a class name.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum ClassNameError {
    #[error("a class name must not be empty")]
    Empty,
    #[error("class name {name:?} is longer than {max} bytes", max = Material::MAX_NAME_BYTES)]
    TooLong { name: String },
    #[error("class name {name:?} holds a control character or surrounding spaces")]
    BadCharacter { name: String },
    #[error("more than {max} distinct class names in one process", max = Material::MAX_CLASSES)]
    TooMany,
}

static REGISTRY: std::sync::RwLock<Vec<&'static str>> = std::sync::RwLock::new(Vec::new());

fn with_registry<T>(read: impl FnOnce(&[&'static str]) -> T) -> T {
    let names = REGISTRY
        .read()
        .unwrap_or_else(|poisoned| poisoned.into_inner());
    if names.is_empty() {
        read(&PAPER_NAMES)
    } else {
        read(&names)
    }
}

const PAPER_NAMES: [&str; Material::COUNT] = [
    "metal",
    "wood",
    "glass",
    "plastic",
    "cardboard",
    "concrete",
    "wall",
    "empty",
];

#[allow(non_upper_case_globals)]
impl Material {
    pub const Metal: Material = Material(0);
    pub const Wood: Material = Material(1);
    pub const Glass: Material = Material(2);
    pub const Plastic: Material = Material(3);
    pub const Cardboard: Material = Material(4);
    pub const Concrete: Material = Material(5);
    /// Hardboard wall.
    pub const Wall: Material = Material(6);
    pub const Empty: Material = Material(7);

    /// The number of the paper's classes.
    pub const COUNT: usize = 8;
    /// The paper's eight classes, in the order of its tables (and of the shipped model's output).
    pub const ALL: [Material; Self::COUNT] = [
        Self::Metal,
        Self::Wood,
        Self::Glass,
        Self::Plastic,
        Self::Cardboard,
        Self::Concrete,
        Self::Wall,
        Self::Empty,
    ];
    /// The most distinct class names one process keeps.
    pub const MAX_CLASSES: usize = 1024;
    /// The longest class name, in bytes.
    pub const MAX_NAME_BYTES: usize = 64;

    /// The class of `name`, adding it to the table if it is new. The paper's eight are matched
    /// without regard to case (`Metal` is `metal`, as older files wrote it); other names are
    /// kept as given.
    pub fn named(name: &str) -> Result<Self, ClassNameError> {
        if let Some(material) = Self::from_name(name) {
            return Ok(material);
        }
        if let Some(paper) = Self::ALL
            .into_iter()
            .find(|m| m.name().eq_ignore_ascii_case(name))
        {
            return Ok(paper);
        }
        if name.is_empty() {
            return Err(ClassNameError::Empty);
        }
        if name.len() > Self::MAX_NAME_BYTES {
            return Err(ClassNameError::TooLong {
                name: name.chars().take(Self::MAX_NAME_BYTES).collect(),
            });
        }
        if name.chars().any(char::is_control) || name.trim() != name {
            return Err(ClassNameError::BadCharacter {
                name: name.to_string(),
            });
        }
        let mut names = REGISTRY
            .write()
            .unwrap_or_else(|poisoned| poisoned.into_inner());
        if names.is_empty() {
            names.extend(PAPER_NAMES);
        }
        // Another thread may have added it since the read above.
        if let Some(index) = names.iter().position(|known| *known == name) {
            return Ok(Self(index as u16));
        }
        if names.len() >= Self::MAX_CLASSES {
            return Err(ClassNameError::TooMany);
        }
        // Bounded by MAX_CLASSES names of MAX_NAME_BYTES each: the table lives as long as the
        // process, so its names may too.
        names.push(Box::leak(name.to_string().into_boxed_str()));
        Ok(Self((names.len() - 1) as u16))
    }

    /// The class of a name already in the table (the paper's eight always are), exactly as
    /// written; `None` for a name never seen.
    pub fn from_name(name: &str) -> Option<Self> {
        with_registry(|names| names.iter().position(|known| *known == name))
            .map(|index| Self(index as u16))
    }

    /// One of the paper's eight by its name (`metal`, ..., `empty`); `None` for any other name.
    pub fn paper_class(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }

    /// The position among the paper's eight, for one of them; `None` for a class of another model.
    pub fn paper_index(self) -> Option<usize> {
        let index = self.0 as usize;
        (index < Self::COUNT).then_some(index)
    }

    /// True for the paper's eight classes.
    pub fn is_paper_class(self) -> bool {
        self.paper_index().is_some()
    }

    pub fn name(self) -> &'static str {
        with_registry(|names| names.get(self.0 as usize).copied()).unwrap_or("?")
    }

    /// The paper's palette (Fig. 6), as RGB; empty taps are drawn grey. A class of another model
    /// gets a colour of its own from its name: the same name has the same colour in every
    /// process and every export, and names differ in hue.
    pub fn color_rgb(self) -> [u8; 3] {
        match self {
            Self::Metal => [135, 206, 235],  // sky blue
            Self::Plastic => [0, 166, 81],   // green
            Self::Concrete => [237, 28, 36], // red
            Self::Glass => [128, 0, 128],    // purple
            Self::Cardboard => [0, 0, 255],  // blue
            Self::Wall => [255, 215, 0],     // yellow
            Self::Wood => [150, 90, 40],     // brown (sepia)
            Self::Empty => [128, 128, 128],
            other => color_of_name(other.name()),
        }
    }

    /// True for a surface that answered, false for the empty tap (the tip touched nothing).
    pub fn is_material(self) -> bool {
        self != Self::Empty
    }
}

/// A stable colour for a class name: the hue comes from a hash of the name (FNV-1a and a mixer,
/// fixed here so it never changes with a library), at a saturation and value that stay readable on white
/// and on the occupancy grid's greys.
fn color_of_name(name: &str) -> [u8; 3] {
    let fnv = name.bytes().fold(0xcbf2_9ce4_8422_2325u64, |hash, byte| {
        (hash ^ u64::from(byte)).wrapping_mul(0x0000_0100_0000_01b3)
    });
    // FNV's top bits barely move when names differ in their last letter: finish with
    // splitmix64's mixer so that every bit depends on every byte.
    let mut hash = fnv ^ (fnv >> 30);
    hash = hash.wrapping_mul(0xbf58_476d_1ce4_e5b9);
    hash ^= hash >> 27;
    hash = hash.wrapping_mul(0x94d0_49bb_1331_11eb);
    hash ^= hash >> 31;
    // The top 53 bits as a fraction of a turn; two bands of value add contrast.
    let hue = (hash >> 11) as f64 / (1u64 << 53) as f64 * 360.0;
    let value = if hash & 1 == 0 { 0.85 } else { 0.62 };
    let saturation = 0.75;
    let chroma = value * saturation;
    let h = hue / 60.0;
    let x = chroma * (1.0 - (h % 2.0 - 1.0).abs());
    let (r, g, b) = match h as u32 {
        0 => (chroma, x, 0.0),
        1 => (x, chroma, 0.0),
        2 => (0.0, chroma, x),
        3 => (0.0, x, chroma),
        4 => (x, 0.0, chroma),
        _ => (chroma, 0.0, x),
    };
    let m = value - chroma;
    [r, g, b].map(|c| ((c + m) * 255.0).round().clamp(0.0, 255.0) as u8)
}

impl std::fmt::Display for Material {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

impl std::fmt::Debug for Material {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Material({})", self.name())
    }
}

impl std::str::FromStr for Material {
    type Err = ClassNameError;

    fn from_str(name: &str) -> Result<Self, Self::Err> {
        Self::named(name)
    }
}

impl Serialize for Material {
    fn serialize<S: serde::Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        serializer.serialize_str(self.name())
    }
}

impl<'de> Deserialize<'de> for Material {
    fn deserialize<D: serde::Deserializer<'de>>(deserializer: D) -> Result<Self, D::Error> {
        struct Visitor;
        impl serde::de::Visitor<'_> for Visitor {
            type Value = Material;

            fn expecting(&self, f: &mut std::fmt::Formatter) -> std::fmt::Result {
                f.write_str("a class name")
            }

            fn visit_str<E: serde::de::Error>(self, name: &str) -> Result<Material, E> {
                Material::named(name).map_err(E::custom)
            }

            fn visit_u32<E: serde::de::Error>(self, index: u32) -> Result<Material, E> {
                Material::ALL
                    .get(index as usize)
                    .copied()
                    .ok_or_else(|| E::custom(format!("material index {index} out of range")))
            }

            fn visit_u64<E: serde::de::Error>(self, index: u64) -> Result<Material, E> {
                self.visit_u32(u32::try_from(index).unwrap_or(u32::MAX))
            }
        }
        if crate::codec::reading_legacy() {
            // Wire version 2 wrote the paper's eight as an enum: a varint index.
            deserializer.deserialize_u32(Visitor)
        } else {
            deserializer.deserialize_str(Visitor)
        }
    }
}

/// What the classifier heard for one tap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MaterialObservation {
    pub stamp_ns: u64,
    pub context: TapContext,
    /// The model's classes, in the order of `probabilities` (the paper's eight, in
    /// [`Material::ALL`] order, for the shipped model).
    pub classes: Vec<Material>,
    /// One probability per class of `classes`, summing to about 1.
    pub probabilities: Vec<f32>,
    /// The most likely class; one of `classes`.
    pub label: Material,
    /// Which model made it (file name and content hash, say), so maps from different models
    /// can be told apart.
    pub model_id: String,
}

impl MaterialObservation {
    /// The most classes one observation may carry.
    pub const MAX_CLASSES: usize = 256;

    pub fn tap_id(&self) -> &TapId {
        &self.context.tap_id
    }

    /// The probability of `material` (0 for a class the model does not know).
    pub fn probability(&self, material: Material) -> f32 {
        self.classes
            .iter()
            .position(|class| *class == material)
            .and_then(|index| self.probabilities.get(index))
            .copied()
            .unwrap_or(0.0)
    }

    /// Each class with its probability, in the model's order.
    pub fn class_probabilities(&self) -> impl Iterator<Item = (Material, f32)> + '_ {
        self.classes
            .iter()
            .copied()
            .zip(self.probabilities.iter().copied())
    }
}

impl Message for MaterialObservation {
    const KIND: MessageKind = MessageKind::MaterialObservation;

    fn validate(&self) -> Result<(), InvalidMessage> {
        self.context.validate()?;
        if self.classes.is_empty() || self.classes.len() > Self::MAX_CLASSES {
            return Err(InvalidMessage::new(format!(
                "{} classes, expected 1 to {}",
                self.classes.len(),
                Self::MAX_CLASSES
            )));
        }
        if self.probabilities.len() != self.classes.len() {
            return Err(InvalidMessage::new(format!(
                "{} probabilities, expected one per class ({})",
                self.probabilities.len(),
                self.classes.len()
            )));
        }
        for (index, class) in self.classes.iter().enumerate() {
            if self.classes[..index].contains(class) {
                return Err(InvalidMessage::new(format!(
                    "class {class} is listed twice"
                )));
            }
        }
        if !self.classes.contains(&self.label) {
            return Err(InvalidMessage::new(format!(
                "the label {} is not one of the observation's classes",
                self.label
            )));
        }
        if self
            .probabilities
            .iter()
            .any(|p| !p.is_finite() || *p < 0.0 || *p > 1.0 + 1e-4)
        {
            return Err(InvalidMessage::new("probabilities must lie in 0..=1"));
        }
        Ok(())
    }

    fn decode_legacy(version: u8, body: &[u8]) -> Option<Result<(Self, usize), postcard::Error>> {
        (version == 2).then(|| {
            crate::codec::take_legacy::<legacy::ObservationV2>(body)
                .map(|(old, used)| (old.into(), used))
        })
    }
}

/// The mapper's answer once an observation is durably stored.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct ObservationAck {
    pub tap_id: TapId,
    /// The map sequence number at which the observation entered the map.
    pub seq: u64,
    /// True when the mapper already had this tap id (a retry); the first copy is kept.
    pub duplicate: bool,
}

impl Message for ObservationAck {
    const KIND: MessageKind = MessageKind::ObservationAck;
}

/// An observation as the map holds it, with the sequence number it was stored under.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct StoredObservation {
    pub seq: u64,
    pub observation: MaterialObservation,
}

/// A stretch of a boundary segment that the taps say is one material.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MaterialSpan {
    /// Distance from the segment's start where the span begins and ends, metres.
    pub from_m: f64,
    pub to_m: f64,
    pub material: Material,
    /// Mean probability of `material` over the span's taps, 0..1.
    pub confidence: f32,
    pub taps: u32,
}

/// A boundary segment with the material labels fused from every tap on it.
///
/// One segment may hold several spans: a door flush with a wall is one straight segment with a
/// wood span between two wall spans.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FusedSegment {
    pub segment_id: u64,
    pub start: Point2,
    pub end: Point2,
    pub spans: Vec<MaterialSpan>,
}

impl FusedSegment {
    /// The point `distance_m` along the segment from its start, clamped to its ends.
    pub fn point_at(&self, distance_m: f64) -> Point2 {
        let (dx, dy) = (self.end.x_m - self.start.x_m, self.end.y_m - self.start.y_m);
        let length = dx.hypot(dy);
        let t = if length > 0.0 {
            (distance_m / length).clamp(0.0, 1.0)
        } else {
            0.0
        };
        Point2::new(self.start.x_m + dx * t, self.start.y_m + dy * t)
    }

    /// The material covering most of the segment's length and its confidence, if any tap hit.
    pub fn dominant(&self) -> Option<(Material, f32)> {
        let mut lengths: Vec<(Material, f64)> = Vec::new();
        for span in &self.spans {
            let length = (span.to_m - span.from_m).max(1e-9);
            match lengths.iter_mut().find(|(m, _)| *m == span.material) {
                Some((_, total)) => *total += length,
                None => lengths.push((span.material, length)),
            }
        }
        // Of equal lengths the later class wins, as it did when classes were a fixed array.
        let (material, _) = lengths
            .iter()
            .copied()
            .max_by(|a, b| a.1.total_cmp(&b.1).then(a.0.cmp(&b.0)))?;
        let confidence = self
            .spans
            .iter()
            .filter(|s| s.material == material)
            .map(|s| s.confidence)
            .fold(0.0f32, f32::max);
        Some((material, confidence))
    }
}

/// The whole material map: the reply of the mapper's queryable, so a late joiner gets everything.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct MaterialMap {
    /// The sequence number of the last change included; updates continue from `seq + 1`.
    pub seq: u64,
    pub observations: Vec<StoredObservation>,
    pub segments: Vec<FusedSegment>,
}

impl MaterialMap {
    /// Taps per class: the paper's eight first (each, even at zero), in [`Material::ALL`]
    /// order, then the other classes that were heard, by name.
    pub fn counts(&self) -> Vec<(Material, u32)> {
        let mut counts: Vec<(Material, u32)> = Material::ALL.map(|m| (m, 0)).to_vec();
        for stored in &self.observations {
            let label = stored.observation.label;
            match counts.iter_mut().find(|(m, _)| *m == label) {
                Some((_, count)) => *count += 1,
                None => counts.push((label, 1)),
            }
        }
        counts[Material::COUNT..].sort_by_key(|(m, _)| m.name());
        counts
    }

    /// Every class the map's observations know of (their models' classes and labels), in the
    /// same order as [`counts`](Self::counts).
    pub fn classes(&self) -> Vec<Material> {
        let mut classes = Material::ALL.to_vec();
        for class in self
            .observations
            .iter()
            .flat_map(|stored| stored.observation.classes.iter())
        {
            if !classes.contains(class) {
                classes.push(*class);
            }
        }
        classes[Material::COUNT..].sort_by_key(|m| m.name());
        classes
    }

    /// The count for one class.
    pub fn count_of(&self, material: Material) -> u32 {
        self.observations
            .iter()
            .filter(|stored| stored.observation.label == material)
            .count() as u32
    }

    /// Applies a live update that follows `self.seq` directly; ignores one already included.
    /// Returns `false` on a gap (the update is ahead of `self.seq + 1`): the caller should
    /// re-query the whole map.
    pub fn apply(&mut self, update: &MaterialMapUpdate) -> bool {
        if update.seq != self.seq + 1 {
            return update.seq <= self.seq;
        }
        self.seq = update.seq;
        self.observations.push(StoredObservation {
            seq: update.seq,
            observation: update.observation.clone(),
        });
        for segment in &update.segments {
            match self
                .segments
                .iter_mut()
                .find(|s| s.segment_id == segment.segment_id)
            {
                Some(existing) => *existing = segment.clone(),
                None => self.segments.push(segment.clone()),
            }
        }
        true
    }
}

impl Message for MaterialMap {
    const KIND: MessageKind = MessageKind::MaterialMap;

    fn validate(&self) -> Result<(), InvalidMessage> {
        self.observations
            .iter()
            .try_for_each(|stored| stored.observation.validate())
    }

    fn decode_legacy(version: u8, body: &[u8]) -> Option<Result<(Self, usize), postcard::Error>> {
        (version == 2).then(|| {
            crate::codec::take_legacy::<legacy::MapV2>(body).map(|(old, used)| (old.into(), used))
        })
    }

    fn to_json(&self) -> serde_json::Value {
        crate::json::material_map_json(self)
    }
}

/// One change to the material map: an observation entered it, and the segments it changed.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MaterialMapUpdate {
    /// Monotonic, starting at 1 and without gaps: a subscriber that sees a gap re-queries.
    pub seq: u64,
    pub observation: MaterialObservation,
    /// The fused segments as they are after this change (only those it touched).
    pub segments: Vec<FusedSegment>,
}

impl Message for MaterialMapUpdate {
    const KIND: MessageKind = MessageKind::MaterialMapUpdate;

    fn validate(&self) -> Result<(), InvalidMessage> {
        self.observation.validate()
    }

    fn decode_legacy(version: u8, body: &[u8]) -> Option<Result<(Self, usize), postcard::Error>> {
        (version == 2).then(|| {
            crate::codec::take_legacy::<legacy::UpdateV2>(body)
                .map(|(old, used)| (old.into(), used))
        })
    }
}

/// Wire version 2, before observations named their classes: every observation was over the
/// paper's eight, in [`Material::ALL`] order. Kept so that old databases and peers stay readable.
mod legacy {
    use serde::Deserialize;

    use super::{
        FusedSegment, Material, MaterialMap, MaterialMapUpdate, MaterialObservation,
        StoredObservation,
    };
    use crate::TapContext;

    #[derive(Deserialize)]
    pub(super) struct ObservationV2 {
        stamp_ns: u64,
        context: TapContext,
        probabilities: Vec<f32>,
        label: Material,
        model_id: String,
    }

    impl From<ObservationV2> for MaterialObservation {
        fn from(old: ObservationV2) -> Self {
            Self {
                stamp_ns: old.stamp_ns,
                context: old.context,
                classes: Material::ALL.to_vec(),
                probabilities: old.probabilities,
                label: old.label,
                model_id: old.model_id,
            }
        }
    }

    #[derive(Deserialize)]
    pub(super) struct StoredV2 {
        seq: u64,
        observation: ObservationV2,
    }

    #[derive(Deserialize)]
    pub(super) struct MapV2 {
        seq: u64,
        observations: Vec<StoredV2>,
        segments: Vec<FusedSegment>,
    }

    impl From<MapV2> for MaterialMap {
        fn from(old: MapV2) -> Self {
            Self {
                seq: old.seq,
                observations: old
                    .observations
                    .into_iter()
                    .map(|stored| StoredObservation {
                        seq: stored.seq,
                        observation: stored.observation.into(),
                    })
                    .collect(),
                segments: old.segments,
            }
        }
    }

    #[derive(Deserialize)]
    pub(super) struct UpdateV2 {
        seq: u64,
        observation: ObservationV2,
        segments: Vec<FusedSegment>,
    }

    impl From<UpdateV2> for MaterialMapUpdate {
        fn from(old: UpdateV2) -> Self {
            Self {
                seq: old.seq,
                observation: old.observation.into(),
                segments: old.segments,
            }
        }
    }
}
