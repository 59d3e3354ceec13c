//! Which oracle: the name traces, request keys and per-oracle counters use.

/// The oracles behind the boundary's traits (the environment is matched by position, not
/// by key, and is not one of them). Serialized as the name traces and request keys use.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, serde::Serialize, serde::Deserialize)]
pub enum OracleKind {
    #[serde(rename = "vlm")]
    Vlm,
    #[serde(rename = "detector")]
    Detector,
    #[serde(rename = "segmenter")]
    Segmenter,
    #[serde(rename = "pointnav")]
    PointNav,
}

impl OracleKind {
    pub const ALL: [OracleKind; 4] = [OracleKind::Vlm, OracleKind::Detector, OracleKind::Segmenter, OracleKind::PointNav];
    pub fn as_str(self) -> &'static str {
        match self {
            OracleKind::Vlm => "vlm",
            OracleKind::Detector => "detector",
            OracleKind::Segmenter => "segmenter",
            OracleKind::PointNav => "pointnav",
        }
    }
    /// Position in [`OracleKind::ALL`] (per-oracle counters are arrays indexed by it).
    pub fn index(self) -> usize {
        self as usize
    }
}

impl std::fmt::Display for OracleKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(self.as_str())
    }
}
