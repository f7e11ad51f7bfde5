use serde::{Deserialize, Serialize};

use crate::{
    codec::{Message, MessageKind},
    InvalidMessage, Point2, TapContext, TapId,
};

/// The paper's eight classes: seven materials and the empty tap (the tip touched nothing).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash, PartialOrd, Ord, Serialize, Deserialize)]
pub enum Material {
    Metal,
    Wood,
    Glass,
    Plastic,
    Cardboard,
    Concrete,
    /// Hardboard wall.
    Wall,
    Empty,
}

impl Material {
    pub const COUNT: usize = 8;
    /// The order of every probability vector.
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

    pub fn index(self) -> usize {
        self as usize
    }

    pub fn from_index(index: usize) -> Option<Self> {
        Self::ALL.get(index).copied()
    }

    pub fn name(self) -> &'static str {
        match self {
            Self::Metal => "metal",
            Self::Wood => "wood",
            Self::Glass => "glass",
            Self::Plastic => "plastic",
            Self::Cardboard => "cardboard",
            Self::Concrete => "concrete",
            Self::Wall => "wall",
            Self::Empty => "empty",
        }
    }

    pub fn from_name(name: &str) -> Option<Self> {
        Self::ALL.into_iter().find(|m| m.name() == name)
    }

    /// The paper's palette (Fig. 6), as RGB. Empty taps are drawn grey.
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
        }
    }

    /// True for the seven materials, false for the empty tap.
    pub fn is_material(self) -> bool {
        self != Self::Empty
    }
}

impl std::fmt::Display for Material {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.name())
    }
}

/// What the classifier heard for one tap.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MaterialObservation {
    pub stamp_ns: u64,
    pub context: TapContext,
    /// One probability per class, in [`Material::ALL`] order, summing to about 1.
    pub probabilities: Vec<f32>,
    pub label: Material,
    /// Which model made it (file name and content hash, say), so maps from different models
    /// can be told apart.
    pub model_id: String,
}

impl MaterialObservation {
    pub fn tap_id(&self) -> &TapId {
        &self.context.tap_id
    }

    /// The probability of `material`.
    pub fn probability(&self, material: Material) -> f32 {
        self.probabilities
            .get(material.index())
            .copied()
            .unwrap_or(0.0)
    }
}

impl Message for MaterialObservation {
    const KIND: MessageKind = MessageKind::MaterialObservation;

    fn validate(&self) -> Result<(), InvalidMessage> {
        self.context.validate()?;
        if self.probabilities.len() != Material::COUNT {
            return Err(InvalidMessage::new(format!(
                "{} probabilities, expected one per class ({})",
                self.probabilities.len(),
                Material::COUNT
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
    /// The material covering most of the segment's length and its confidence, if any tap hit.
    pub fn dominant(&self) -> Option<(Material, f32)> {
        let mut lengths = [0.0f64; Material::COUNT];
        for span in &self.spans {
            lengths[span.material.index()] += (span.to_m - span.from_m).max(1e-9);
        }
        let (index, _) = lengths
            .iter()
            .enumerate()
            .filter(|(_, len)| **len > 0.0)
            .max_by(|a, b| a.1.total_cmp(b.1))?;
        let material = Material::from_index(index)?;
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
    /// Taps per class, in [`Material::ALL`] order.
    pub fn counts(&self) -> [u32; Material::COUNT] {
        let mut counts = [0u32; Material::COUNT];
        for stored in &self.observations {
            counts[stored.observation.label.index()] += 1;
        }
        counts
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
}
