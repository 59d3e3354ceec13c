//! Object classes, room types, and the per-pixel semantic encoding shared by the
//! simulator and the simulated oracles (the target categories are [`crate::task::Category`]).

pub use crate::task::Category;
use serde::{Deserialize, Serialize};

/// Every object class the simulator places: the six targets and the distractors.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ObjectClass {
    Chair,
    Bed,
    Plant,
    Toilet,
    TvMonitor,
    Sofa,
    Table,
    Cabinet,
    Sink,
    Bathtub,
    Counter,
    Desk,
    Wardrobe,
    Bookshelf,
}

impl ObjectClass {
    /// The object class of a target category.
    pub fn of(c: Category) -> ObjectClass {
        match c {
            Category::Chair => ObjectClass::Chair,
            Category::Bed => ObjectClass::Bed,
            Category::Plant => ObjectClass::Plant,
            Category::Toilet => ObjectClass::Toilet,
            Category::TvMonitor => ObjectClass::TvMonitor,
            Category::Sofa => ObjectClass::Sofa,
        }
    }
    pub const ALL: [ObjectClass; 14] = [
        ObjectClass::Chair,
        ObjectClass::Bed,
        ObjectClass::Plant,
        ObjectClass::Toilet,
        ObjectClass::TvMonitor,
        ObjectClass::Sofa,
        ObjectClass::Table,
        ObjectClass::Cabinet,
        ObjectClass::Sink,
        ObjectClass::Bathtub,
        ObjectClass::Counter,
        ObjectClass::Desk,
        ObjectClass::Wardrobe,
        ObjectClass::Bookshelf,
    ];
    pub fn code(self) -> u8 {
        self as u8
    }
    pub fn from_code(c: u8) -> Option<Self> {
        Self::ALL.get(c as usize).copied()
    }
    pub fn target(self) -> Option<Category> {
        Category::ALL.into_iter().find(|c| ObjectClass::of(*c) == self)
    }
    pub fn as_str(self) -> &'static str {
        match self {
            ObjectClass::Chair => "chair",
            ObjectClass::Bed => "bed",
            ObjectClass::Plant => "plant",
            ObjectClass::Toilet => "toilet",
            ObjectClass::TvMonitor => "tv_monitor",
            ObjectClass::Sofa => "sofa",
            ObjectClass::Table => "table",
            ObjectClass::Cabinet => "cabinet",
            ObjectClass::Sink => "sink",
            ObjectClass::Bathtub => "bathtub",
            ObjectClass::Counter => "counter",
            ObjectClass::Desk => "desk",
            ObjectClass::Wardrobe => "wardrobe",
            ObjectClass::Bookshelf => "bookshelf",
        }
    }
    /// Base albedo used by the renderer and the top-down pictures.
    pub fn color(self) -> [u8; 3] {
        match self {
            ObjectClass::Chair => [200, 120, 40],
            ObjectClass::Bed => [70, 110, 200],
            ObjectClass::Plant => [40, 160, 60],
            ObjectClass::Toilet => [235, 235, 240],
            ObjectClass::TvMonitor => [30, 30, 35],
            ObjectClass::Sofa => [150, 40, 60],
            ObjectClass::Table => [140, 95, 60],
            ObjectClass::Cabinet => [110, 80, 55],
            ObjectClass::Sink => [190, 200, 210],
            ObjectClass::Bathtub => [215, 225, 230],
            ObjectClass::Counter => [120, 120, 125],
            ObjectClass::Desk => [160, 125, 85],
            ObjectClass::Wardrobe => [95, 70, 50],
            ObjectClass::Bookshelf => [130, 85, 45],
        }
    }
}

/// Room types of the procedural houses.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RoomType {
    LivingRoom,
    Kitchen,
    Bedroom,
    Bathroom,
    Hallway,
    Office,
    DiningRoom,
}

impl RoomType {
    pub const ALL: [RoomType; 7] = [
        RoomType::LivingRoom,
        RoomType::Kitchen,
        RoomType::Bedroom,
        RoomType::Bathroom,
        RoomType::Hallway,
        RoomType::Office,
        RoomType::DiningRoom,
    ];
    pub fn code(self) -> u8 {
        self as u8
    }
    pub fn from_code(c: u8) -> Option<Self> {
        Self::ALL.get(c as usize).copied()
    }
    pub fn as_str(self) -> &'static str {
        match self {
            RoomType::LivingRoom => "living_room",
            RoomType::Kitchen => "kitchen",
            RoomType::Bedroom => "bedroom",
            RoomType::Bathroom => "bathroom",
            RoomType::Hallway => "hallway",
            RoomType::Office => "office",
            RoomType::DiningRoom => "dining_room",
        }
    }
    /// Floor albedo and wall albedo: room types look different, as in real homes.
    pub fn floor_color(self) -> [u8; 3] {
        match self {
            RoomType::LivingRoom => [150, 105, 65],
            RoomType::Kitchen => [200, 200, 190],
            RoomType::Bedroom => [120, 100, 140],
            RoomType::Bathroom => [170, 200, 215],
            RoomType::Hallway => [135, 130, 120],
            RoomType::Office => [100, 110, 100],
            RoomType::DiningRoom => [165, 120, 80],
        }
    }
    pub fn wall_color(self) -> [u8; 3] {
        match self {
            RoomType::LivingRoom => [225, 215, 190],
            RoomType::Kitchen => [240, 235, 200],
            RoomType::Bedroom => [190, 205, 230],
            RoomType::Bathroom => [210, 240, 235],
            RoomType::Hallway => [220, 220, 220],
            RoomType::Office => [205, 225, 200],
            RoomType::DiningRoom => [235, 205, 190],
        }
    }
    /// The floor pattern family (planks, tiles, carpet, stone).
    pub fn floor_pattern(self) -> FloorPattern {
        match self {
            RoomType::LivingRoom | RoomType::DiningRoom => FloorPattern::Planks,
            RoomType::Kitchen | RoomType::Bathroom => FloorPattern::Tiles,
            RoomType::Bedroom | RoomType::Office => FloorPattern::Carpet,
            RoomType::Hallway => FloorPattern::Stone,
        }
    }
}

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FloorPattern {
    Planks,
    Tiles,
    Carpet,
    Stone,
}

/// What a pixel of the semantic image shows. Encoded in 32 bits per pixel as
/// `kind << 24 | class << 16 | instance`, see [`Semantic::encode`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Hash, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum Semantic {
    Void,
    Object {
        class: ObjectClass,
        instance: u16,
    },
    Floor {
        room: RoomType,
    },
    Wall {
        room: RoomType,
    },
    DoorFrame,
    Ceiling,
    /// A mark drawn onto the image ([`crate::oracle::frame::SEMANTIC_MARK`]: the box of a
    /// verification request), not part of the world.
    Mark,
}

impl Semantic {
    pub fn encode(self) -> u32 {
        match self {
            Semantic::Void => 0,
            Semantic::Object { class, instance } => (1 << 24) | ((class.code() as u32) << 16) | instance as u32,
            Semantic::Floor { room } => (2 << 24) | ((room.code() as u32) << 16),
            Semantic::Wall { room } => (3 << 24) | ((room.code() as u32) << 16),
            Semantic::DoorFrame => 4 << 24,
            Semantic::Ceiling => 5 << 24,
            Semantic::Mark => crate::oracle::frame::SEMANTIC_MARK,
        }
    }
    /// Whether `v` is of the object kind (what [`Self::decode`] makes an `Object` of, when
    /// its class is known): the top byte alone, for scans that skip every other pixel
    /// without decoding it.
    #[inline]
    pub fn is_object_code(v: u32) -> bool {
        v >> 24 == 1
    }
    pub fn decode(v: u32) -> Semantic {
        let kind = v >> 24;
        let class = ((v >> 16) & 0xff) as u8;
        let inst = (v & 0xffff) as u16;
        match kind {
            1 => match ObjectClass::from_code(class) {
                Some(class) => Semantic::Object { class, instance: inst },
                None => Semantic::Void,
            },
            2 => RoomType::from_code(class).map_or(Semantic::Void, |room| Semantic::Floor { room }),
            3 => RoomType::from_code(class).map_or(Semantic::Void, |room| Semantic::Wall { room }),
            4 => Semantic::DoorFrame,
            5 => Semantic::Ceiling,
            6 => Semantic::Mark,
            _ => Semantic::Void,
        }
    }
}

/// What the world shows inside a box of a semantic image (x0, y0, x1, y1 in pixels,
/// inclusive): the object instance covering most of the box's pixels, if any object
/// does (ties to the lower instance). For failure analysis only: what a wrong stop took
/// for the target.
pub fn object_in_box(sem: &[u32], width: u32, height: u32, bbox: [f32; 4]) -> Option<(ObjectClass, u16)> {
    let clamp = |v: f32, hi: u32| (v.max(0.0) as u32).min(hi.saturating_sub(1));
    let (x0, y0, x1, y1) = (clamp(bbox[0], width), clamp(bbox[1], height), clamp(bbox[2], width), clamp(bbox[3], height));
    let mut counts: std::collections::BTreeMap<(u16, u8), usize> = std::collections::BTreeMap::new();
    for y in y0..=y1 {
        for x in x0..=x1 {
            if let Some(&v) = sem.get((y * width + x) as usize) {
                if let Semantic::Object { class, instance } = Semantic::decode(v) {
                    *counts.entry((instance, class.code())).or_default() += 1;
                }
            }
        }
    }
    let best = counts.iter().max_by(|a, b| a.1.cmp(b.1).then(b.0.cmp(a.0)))?;
    ObjectClass::from_code(best.0 .1).map(|c| (c, best.0 .0))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_target_classes_are_the_categories_in_their_order_and_names() {
        // The six targets appear in both enums (the classes add the distractors, and their
        // discriminants are the semantic codes); this pins the two lists together.
        for (i, c) in Category::ALL.into_iter().enumerate() {
            let class = ObjectClass::of(c);
            assert_eq!((class.code() as usize, class.as_str(), class.target()), (i, c.as_str(), Some(c)));
        }
        assert!(ObjectClass::ALL[Category::ALL.len()..].iter().all(|o| o.target().is_none()));
    }
    #[test]
    fn semantic_roundtrip() {
        for s in [
            Semantic::Void,
            Semantic::Object { class: ObjectClass::Sofa, instance: 17 },
            Semantic::Floor { room: RoomType::Kitchen },
            Semantic::Wall { room: RoomType::Office },
            Semantic::DoorFrame,
            Semantic::Ceiling,
            Semantic::Mark,
        ] {
            assert_eq!(Semantic::decode(s.encode()), s);
        }
    }
    #[test]
    fn the_object_in_a_box_is_the_instance_covering_most_of_it() {
        let chair = Semantic::Object { class: ObjectClass::Chair, instance: 3 }.encode();
        let sofa = Semantic::Object { class: ObjectClass::Sofa, instance: 9 }.encode();
        let floor = Semantic::Floor { room: RoomType::Kitchen }.encode();
        // 4x2: row 0 chair chair sofa floor, row 1 sofa sofa sofa floor.
        let sem = [chair, chair, sofa, floor, sofa, sofa, sofa, floor];
        assert_eq!(object_in_box(&sem, 4, 2, [0.0, 0.0, 3.0, 1.0]), Some((ObjectClass::Sofa, 9)));
        assert_eq!(object_in_box(&sem, 4, 2, [0.0, 0.0, 1.0, 0.0]), Some((ObjectClass::Chair, 3)));
        assert_eq!(object_in_box(&sem, 4, 2, [3.0, 0.0, 9.0, 5.0]), None, "floor only; the box is clamped to the image");
    }
    #[test]
    fn category_parse() {
        assert_eq!("tv_monitor".parse::<Category>().unwrap(), Category::TvMonitor);
        assert!("couch".parse::<Category>().is_err());
    }
}
