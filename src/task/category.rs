//! The six HM3D ObjectNav target categories: what an episode asks the agent to find.

use serde::{Deserialize, Serialize};
use std::fmt;
use std::str::FromStr;

/// The six HM3D ObjectNav target categories (the paper's "couch" is `sofa`).
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Category {
    Chair,
    Bed,
    Plant,
    Toilet,
    TvMonitor,
    Sofa,
}

impl Category {
    pub const ALL: [Category; 6] = [Category::Chair, Category::Bed, Category::Plant, Category::Toilet, Category::TvMonitor, Category::Sofa];
    pub fn as_str(self) -> &'static str {
        match self {
            Category::Chair => "chair",
            Category::Bed => "bed",
            Category::Plant => "plant",
            Category::Toilet => "toilet",
            Category::TvMonitor => "tv_monitor",
            Category::Sofa => "sofa",
        }
    }
    /// The word used in prompts (the paper's Listing 1 says "couch").
    pub fn prompt_name(self) -> &'static str {
        match self {
            Category::Chair => "chair",
            Category::Bed => "bed",
            Category::Plant => "potted plant",
            Category::Toilet => "toilet",
            Category::TvMonitor => "tv",
            Category::Sofa => "couch",
        }
    }
}

impl fmt::Display for Category {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.as_str())
    }
}

#[derive(Debug, thiserror::Error)]
#[error("unknown category `{0}` (expected one of: chair, bed, plant, toilet, tv_monitor, sofa)")]
pub struct UnknownCategory(pub String);

impl FromStr for Category {
    type Err = UnknownCategory;
    fn from_str(s: &str) -> Result<Self, Self::Err> {
        Category::ALL.into_iter().find(|c| c.as_str() == s).ok_or_else(|| UnknownCategory(s.to_string()))
    }
}
