//! The builtin simulator on hand-built layouts: depth of a known wall, occlusion,
//! collision and sliding, geodesic distance.

use histnav::math::Pose2;
use histnav::oracle::env::{CameraSpec, Env};
use histnav::oracle::frame::Frame;
use histnav::sim::category::{Category, ObjectClass, RoomType, Semantic};
use histnav::sim::house::{House, Material, Object, Prism, Rect, Room, CEILING_HEIGHT};
use histnav::sim::render::Renderer;
use histnav::sim::scene::Scene;
use histnav::sim::{BuiltinEnv, OdometryNoise};
use std::sync::Arc;

/// A 6 m × 4 m room; optional extra walls and objects.
fn room(walls: &[Rect], objects: &[(ObjectClass, Rect, f64, f64)]) -> Scene {
    let (w, h, t) = (6.0, 4.0, 0.1);
    let mut prisms: Vec<Prism> =
        [Rect::new(-t, -t, w + t, 0.0), Rect::new(-t, h, w + t, h + t), Rect::new(-t, 0.0, 0.0, h), Rect::new(w, 0.0, w + t, h)]
            .into_iter()
            .chain(walls.iter().copied())
            .map(|rect| Prism { rect, z0: 0.0, z1: CEILING_HEIGHT, material: Material::Wall })
            .collect();
    let mut objs = Vec::new();
    for (i, &(class, rect, z0, z1)) in objects.iter().enumerate() {
        let id = i as u16 + 1;
        objs.push(Object { id, class, rect, z0, z1, room: 0 });
        prisms.push(Prism { rect, z0, z1, material: Material::Object(id) });
    }
    Scene::new(House {
        seed: 0,
        width: w,
        height: h,
        rooms: vec![Room { id: 0, kind: RoomType::LivingRoom, rect: Rect::new(0.0, 0.0, w, h) }],
        doorways: vec![],
        objects: objs,
        prisms,
    })
}

fn render(scene: &Scene, pose: Pose2) -> (CameraSpec, Frame) {
    let cam = CameraSpec::with_resolution(160, 120);
    let mut f = Frame::blank(cam.width, cam.height);
    Renderer::new().render(scene, &cam, &pose, &mut f);
    (cam, f)
}

#[test]
fn depth_of_a_known_wall_and_floor() {
    let scene = room(&[], &[]);
    let (cam, f) = render(&scene, Pose2::new(2.0, 2.0, 0.0));
    let w = cam.width as usize;
    // The wall at x = 6 is 4 m ahead: z-depth 4 at the horizon, in every column that sees it.
    for u in [40, 79, 80, 120] {
        let d = f.depth[59 * w + u];
        assert!((d - 4.0).abs() < 1e-4, "column {u}: depth {d}");
        assert_eq!(Semantic::decode(f.semantic.as_ref().unwrap()[59 * w + u]), Semantic::Wall { room: RoomType::LivingRoom });
    }
    // The bottom row sees the floor at 0.88 / tan(angle below the horizon).
    let wv = (cam.cy() - 119.5) / cam.focal();
    let want = (0.88 / -wv) as f32;
    let d = f.depth[119 * w + 80];
    assert!((d - want).abs() < 1e-4, "floor depth {d}, want {want}");
    assert_eq!(Semantic::decode(f.semantic.as_ref().unwrap()[119 * w + 80]), Semantic::Floor { room: RoomType::LivingRoom });
    // Out of range is clipped to the maximum, as Habitat reports it.
    let (_, f2) = render(&room(&[], &[]), Pose2::new(0.3, 2.0, 0.0));
    assert_eq!(f2.depth[59 * w + 80], 5.0);
    // Images are shaded and textured, not flat colour fields.
    let mut colours: Vec<[u8; 3]> = f.rgb.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
    colours.sort();
    colours.dedup();
    assert!(colours.len() > 50, "only {} distinct colours", colours.len());
}

#[test]
fn an_object_behind_another_is_hidden() {
    let front = (ObjectClass::Sofa, Rect::new(3.0, 1.5, 3.5, 2.5), 0.0, 1.0);
    let behind = (ObjectClass::Chair, Rect::new(4.0, 1.8, 4.4, 2.2), 0.0, 0.8);
    let scene = room(&[], &[front, behind]);
    let (_, f) = render(&scene, Pose2::new(2.0, 2.0, 0.0));
    let seen = |class: ObjectClass| {
        f.semantic.as_ref().unwrap().iter().any(|&c| matches!(Semantic::decode(c), Semantic::Object { class: k, .. } if k == class))
    };
    assert!(seen(ObjectClass::Sofa));
    assert!(!seen(ObjectClass::Chair), "the chair is behind the taller sofa");
    // From the side both are visible.
    let (_, f) = render(&scene, Pose2::new(3.7, 0.4, std::f64::consts::FRAC_PI_2));
    let seen = |class: ObjectClass| {
        f.semantic.as_ref().unwrap().iter().any(|&c| matches!(Semantic::decode(c), Semantic::Object { class: k, .. } if k == class))
    };
    assert!(seen(ObjectClass::Sofa) && seen(ObjectClass::Chair));
}

fn env_at(scene: Scene, start: Pose2) -> BuiltinEnv {
    let scene = Arc::new(scene);
    let field = Arc::new(scene.goal_field(Category::Sofa));
    BuiltinEnv::new(scene, field, CameraSpec::with_resolution(32, 24), Category::Sofa, start, OdometryNoise::default(), 1)
}

#[test]
fn collision_and_sliding() {
    let sofa = (ObjectClass::Sofa, Rect::new(4.5, 3.0, 5.5, 3.8), 0.0, 0.8);
    // Head-on into the wall at y = 0: stops at the agent radius, x unchanged.
    let mut env = env_at(room(&[], &[sofa]), Pose2::new(1.0, 0.3, -std::f64::consts::FRAC_PI_2));
    assert!(env.move_forward());
    let p = env.true_pose();
    assert!((p.x - 1.0).abs() < 1e-9 && p.y >= 0.18 && p.y < 0.3, "{p:?}");
    // At 30° to the wall: slides along it.
    let mut env = env_at(room(&[], &[sofa]), Pose2::new(1.0, 0.25, -std::f64::consts::FRAC_PI_3));
    assert!(env.move_forward());
    let p = env.true_pose();
    assert!(p.y >= 0.18 && p.x > 1.1, "slid along the wall: {p:?}");
    // In the open: no collision, exactly 0.25 m.
    let mut env = env_at(room(&[], &[sofa]), Pose2::new(2.0, 2.0, 0.0));
    assert!(!env.move_forward());
    assert!((env.true_pose().x - 2.25).abs() < 1e-12);
    // Turns are exactly 30°, and stop ends the episode.
    env.reset().unwrap();
    env.step(histnav::Action::TurnLeft).unwrap();
    assert!((env.true_pose().yaw - 30f64.to_radians()).abs() < 1e-12);
    env.step(histnav::Action::Stop).unwrap();
    assert!(env.step(histnav::Action::MoveForward).is_err());
}

#[test]
fn geodesic_distance_around_a_partition() {
    // A partition at x = 3 from y = 0 to y = 3 leaves a 1 m gap at the top.
    let scene = room(&[Rect::new(2.95, 0.0, 3.05, 3.0)], &[]);
    let nav = &scene.nav;
    let goal = nav.cell(4.5, 0.5).unwrap();
    let field = nav.distance_field(&[goal]);
    let d = field.at(nav, 1.5, 0.5);
    // Lower bound: through the gap's nearest free point (3, 3.23); the grid adds ≤ 8 %.
    let lower = 2.0 * ((1.5f64).powi(2) + (2.73f64).powi(2)).sqrt();
    assert!(d >= lower - 0.05 && d <= lower * 1.08 + 0.1, "geodesic {d}, lower bound {lower}");
    // Straight line where nothing is in between.
    let d2 = field.at(nav, 4.5, 2.5);
    assert!((d2 - 2.0).abs() < 0.06, "{d2}");
}

#[test]
fn success_is_measured_to_the_footprint() {
    let sofa = (ObjectClass::Sofa, Rect::new(4.0, 1.5, 5.0, 2.5), 0.0, 0.8);
    let mut env = env_at(room(&[], &[sofa]), Pose2::new(3.2, 2.0, 0.0));
    env.reset().unwrap();
    env.step(histnav::Action::Stop).unwrap();
    let m = env.measures();
    assert!(m.success && m.called_stop, "0.8 m from the footprint: {m:?}");
    assert!((m.euclidean_to_goal - 0.8).abs() < 1e-9);
    let mut env = env_at(room(&[], &[sofa]), Pose2::new(2.5, 2.0, 0.0));
    env.reset().unwrap();
    env.step(histnav::Action::Stop).unwrap();
    assert!(!env.measures().success, "1.5 m away");
}
