use super::*;
use crate::core::grid::{ChangeLog, MapGeometry};
use crate::core::obstacle_map::ObstacleConfig;
use proptest::prelude::*;

fn map(obstacles: &[(usize, usize)]) -> ObstacleMap {
    let geo = MapGeometry { size: 48, cell_m: 0.05 };
    let mut m = ObstacleMap::new(geo, ObstacleConfig::default());
    let mut log = ChangeLog::default();
    m.mark_free_disc(0.0, 0.0, 0.8, &mut log);
    for &(i, j) in obstacles {
        m.add_obstacle(j * geo.size + i, &mut log);
    }
    m
}

proptest! {
    // A lazily advanced search answers every question as the search run to its end
    // does: costs of targets and of other cells, the nearest of a group, paths.
    #[test]
    fn lazy_answers_equal_finished_ones(
        obstacles in proptest::collection::vec((8usize..40, 8usize..40), 0..120),
        targets in proptest::collection::vec((6usize..42, 6usize..42), 1..12),
        groups in proptest::collection::vec(proptest::collection::vec(0usize..12, 1..5), 1..4),
        probe in (0usize..48, 0usize..48),
    ) {
        let m = map(&obstacles);
        let n = m.geo.size;
        let start = m.geo.cell(0.0, 0.0).unwrap();
        let targets: Vec<u32> = targets.iter().map(|&(i, j)| (j * n + i) as u32).collect();
        let mut eager = Planner::new(m.geo.cells());
        eager.plan(&m, start, 3, &targets);
        eager.finish();
        let mut lazy = Planner::new(m.geo.cells());
        lazy.plan(&m, start, 3, &targets);
        for g in &groups {
            let cells: Vec<u32> = g.iter().map(|&k| targets[k % targets.len()]).collect();
            let want = cells.iter().copied().filter_map(|c| eager.cost_m(c as usize, 1.0).map(|d| (d, c))).min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))).map(|x| x.1);
            prop_assert_eq!(lazy.nearest(&cells), want);
            if let Some(c) = want {
                prop_assert_eq!(lazy.path_to(c as usize).to_vec(), eager.path_to(c as usize).to_vec());
            }
        }
        for &t in &targets {
            prop_assert_eq!(lazy.cost_m(t as usize, 0.05), eager.cost_m(t as usize, 0.05));
        }
        let p = probe.1 * n + probe.0;
        prop_assert_eq!(lazy.cost_m(p, 0.05), eager.cost_m(p, 0.05));
        prop_assert_eq!(lazy.path_to(p).to_vec(), eager.path_to(p).to_vec());
        // A group with a cell that is not a target is ranked on the finished search.
        let mixed = [targets[0], p as u32];
        let want = mixed.iter().copied().filter_map(|c| eager.cost_m(c as usize, 1.0).map(|d| (d, c))).min_by(|a, b| a.0.total_cmp(&b.0).then(a.1.cmp(&b.1))).map(|x| x.1);
        let mut fresh = Planner::new(m.geo.cells());
        fresh.plan(&m, start, 3, &targets);
        prop_assert_eq!(fresh.nearest(&mixed), want);
    }
}

proptest! {
    // The search takes each distance's buckets once and pushes into them as the
    // reference indexes them per move: after every pause (at a distance, at a queried
    // cell, at its end) both hold the same grids, the same queue entries in the same
    // order and the same search state, over maps with obstacles and their inflated
    // margins (the penalised moves) and targets settled or not.
    #[test]
    fn the_search_pauses_where_the_reference_search_pauses_in_the_same_state(
        obstacles in proptest::collection::vec((8usize..40, 8usize..40), 0..160),
        targets in proptest::collection::vec((2usize..46, 2usize..46), 0..10),
        pauses in proptest::collection::vec((0u8..3, 0u32..400, 2usize..46, 2usize..46), 1..6),
        margin in 0usize..6,
    ) {
        let m = map(&obstacles);
        let n = m.geo.size;
        let start = m.geo.cell(0.0, 0.0).unwrap();
        let targets: Vec<u32> = targets.iter().map(|&(i, j)| (j * n + i) as u32).collect();
        let (mut a, mut b) = (Planner::new(m.geo.cells()), Planner::new(m.geo.cells()));
        a.plan(&m, start, margin, &targets);
        b.plan(&m, start, margin, &targets);
        for &(kind, bound, i, j) in &pauses {
            let until = match kind {
                0 => Until::Past(bound),
                1 => Until::Query,
                _ => Until::Over,
            };
            // A queried cell: a target or any cell of the region.
            let q = if targets.is_empty() || bound % 2 == 0 { (j * n + i) as u32 } else { targets[bound as usize % targets.len()] };
            a.mark(&[q], true);
            b.mark(&[q], true);
            a.advance(until);
            b.advance_reference(until);
            a.mark(&[q], false);
            b.mark(&[q], false);
            prop_assert_eq!(a.differs_from(&b), None, "after {:?}", until);
        }
    }
}

/// The answers a planner gives to a round of questions: the nearest of each group,
/// every target's cost, and a probe cell's cost and path.
fn answers(p: &mut Planner, targets: &[u32], groups: &[Vec<usize>], probe: usize) -> Vec<String> {
    let mut out = Vec::new();
    for g in groups.iter().filter(|_| !targets.is_empty()) {
        let cells: Vec<u32> = g.iter().map(|&k| targets[k % targets.len()]).collect();
        let near = p.nearest(&cells);
        out.push(format!("nearest {near:?}"));
        if let Some(c) = near {
            out.push(format!("path {:?}", p.path_to(c as usize)));
        }
    }
    for &t in targets {
        out.push(format!("cost {t} {:?}", p.cost_m(t as usize, 0.05)));
    }
    out.push(format!("probe {:?} {:?}", p.cost_m(probe, 0.05), p.path_to(probe)));
    out
}

/// The inputs a search depends on, as the tests see them: the region, the start, the
/// region's classes and the set of targets inside it, and whether one lies outside.
type Inputs = (Option<CellRect>, Option<usize>, Vec<u8>, std::collections::BTreeSet<usize>, bool);

fn inputs(fresh: &Planner, m: &ObstacleMap, targets: &[u32]) -> Inputs {
    let r = fresh.region.unwrap();
    let n = m.geo.size;
    let classes = (r.j0..=r.j1).flat_map(|j| m.classes()[j * n + r.i0..=j * n + r.i1].to_vec()).collect();
    let inside = targets.iter().filter_map(|&t| fresh.local(t as usize)).collect();
    let outside = targets.iter().any(|&t| fresh.local(t as usize).is_none());
    (fresh.region, fresh.start, classes, inside, outside)
}

proptest! {
    // One planner through a sequence of plans holds, after each round of questions,
    // the state of a new planner asked the same questions since its search began, and
    // gives the same answers: a plan from the inputs of the search under way (an
    // unchanged map and start, the targets the same set in any order or with repeats)
    // goes on with it, and any change — an obstacle, the start, a target more or fewer,
    // one outside — starts a new search.
    #[test]
    fn a_plan_from_the_same_inputs_goes_on_with_the_search_under_way(
        obstacles in proptest::collection::vec((8usize..40, 8usize..40), 0..80),
        targets in proptest::collection::vec((2usize..46, 2usize..46), 1..8),
        plans in proptest::collection::vec((0u8..6, 6usize..42, 6usize..42), 1..7),
        groups in proptest::collection::vec(proptest::collection::vec(0usize..8, 1..4), 0..3),
        questions in 0usize..3,
    ) {
        let mut m = map(&obstacles);
        let n = m.geo.size;
        let mut log = ChangeLog::default();
        let mut start = m.geo.cell(0.0, 0.0).unwrap();
        let mut targets: Vec<u32> = targets.iter().map(|&(i, j)| (j * n + i) as u32).collect();
        let mut kept = Planner::new(m.geo.cells());
        // The inputs of the search under way, and the probes asked of it so far.
        let mut under_way: Option<Inputs> = None;
        let mut asked: Vec<(Vec<u32>, usize)> = Vec::new();
        for (round, &(change, i, j)) in plans.iter().enumerate() {
            match change {
                0 | 1 => {}
                2 => m.add_obstacle(j * n + i, &mut log),
                3 => start = m.geo.cell(0.05 * (i as f64 - 24.0) / 8.0, 0.05 * (j as f64 - 24.0) / 8.0).unwrap(),
                4 => {
                    targets.reverse();
                    targets.push(targets[0]);
                }
                _ => {
                    if i % 2 == 0 && targets.len() > 1 {
                        targets.pop();
                    } else {
                        targets.push((j * n + i) as u32);
                    }
                }
            }
            kept.plan(&m, start, 3, &targets);
            let mut fresh = Planner::new(m.geo.cells());
            fresh.plan(&m, start, 3, &targets);
            let now = inputs(&fresh, &m, &targets);
            if under_way.as_ref() != Some(&now) {
                (under_way, asked) = (Some(now), Vec::new());
            }
            // Some rounds ask nothing, so the next plan may meet a search not begun.
            let probe = j * n + i;
            if (round + questions) % 3 != 0 {
                asked.push((targets.clone(), probe));
                prop_assert_eq!(answers(&mut kept, &targets, &groups, probe), answers(&mut fresh, &targets, &groups, probe), "round {}", round);
            }
            // The new planner asked what the search under way was asked, round by round
            // (each round's questions are about its own list of targets).
            let mut replay = Planner::new(m.geo.cells());
            replay.plan(&m, start, 3, &targets);
            for (t, p) in &asked {
                answers(&mut replay, t, &groups, *p);
            }
            // (The last path is an answer's buffer, not the search: not compared.)
            (kept.path, replay.path) = (Vec::new(), Vec::new());
            prop_assert_eq!(kept.differs_from(&replay), None, "round {}", round);
        }
    }
}

/// A map with walls: runs of obstacle cells across the known disc, so that paths bend
/// round them and an aimed search meets dead ends on its way (with the inflated margin
/// along each wall, the moves that cost extra).
fn walled(walls: &[(usize, usize, usize, bool)]) -> ObstacleMap {
    let mut m = map(&[]);
    let n = m.geo.size;
    let mut log = ChangeLog::default();
    for &(i, j, len, across) in walls {
        for k in 0..len {
            let (i, j) = if across { (i + k, j) } else { (i, j + k) };
            if i < n && j < n {
                m.add_obstacle(j * n + i, &mut log);
            }
        }
    }
    m
}

proptest! {
    // A search aimed at the first question's targets gives every answer the reference
    // search gives, whatever is asked after, in any order: the nearest of a group, a
    // target's cost and path (exact costs, searched only toward them), and a cell that
    // is not a target (the reference search, from the start again) — over walled maps,
    // from any start, targets inside the region or out.
    #[test]
    fn an_aimed_search_answers_every_question_as_the_reference_search(
        walls in proptest::collection::vec((6usize..42, 6usize..42, 1usize..30, any::<bool>()), 0..7),
        start in (14usize..34, 14usize..34),
        targets in proptest::collection::vec((2usize..46, 2usize..46), 1..10),
        questions in proptest::collection::vec((0u8..5, proptest::collection::vec(0usize..10, 1..4), (0usize..48, 0usize..48)), 1..8),
        margin in 0usize..5,
    ) {
        let m = walled(&walls);
        let n = m.geo.size;
        let start = start.1 * n + start.0;
        let targets: Vec<u32> = targets.iter().map(|&(i, j)| (j * n + i) as u32).collect();
        let mut reference = Planner::new(m.geo.cells());
        reference.plan(&m, start, margin, &targets);
        reference.finish();
        let mut aimed = Planner::new(m.geo.cells());
        aimed.plan(&m, start, margin, &targets);
        for (q, (kind, group, (i, j))) in questions.iter().enumerate() {
            let cells: Vec<u32> = group.iter().map(|&k| targets[k % targets.len()]).collect();
            let (t, cell) = (cells[0] as usize, j * n + i);
            match kind {
                0 => prop_assert_eq!(aimed.nearest(&cells), reference.nearest(&cells), "question {}", q),
                1 => prop_assert_eq!(aimed.cost_m(t, 0.05), reference.cost_m(t, 0.05), "question {}", q),
                2 => prop_assert_eq!(aimed.path_to(t).to_vec(), reference.path_to(t).to_vec(), "question {}", q),
                3 => prop_assert_eq!(aimed.cost_m(cell, 0.05), reference.cost_m(cell, 0.05), "question {}", q),
                _ => prop_assert_eq!(aimed.path_to(cell).to_vec(), reference.path_to(cell).to_vec(), "question {}", q),
            }
        }
        // And every target's path at the end, whatever the questions left behind.
        for &t in &targets {
            prop_assert_eq!(aimed.path_to(t as usize).to_vec(), reference.path_to(t as usize).to_vec());
        }
    }
}

#[test]
fn an_aimed_path_breaks_a_tie_with_a_neighbour_not_yet_settled_as_the_reference_does() {
    // Found by the property test above: on the descent from the target, a neighbour
    // the aimed search has not settled costs exactly as much as the settled one taken,
    // at a lower index. Its key says only "no less", so the search must go on until it
    // is settled, and the descent then takes it, as the reference's does.
    let m = walled(&[(19, 19, 1, false)]);
    let n = m.geo.size;
    let (start, target) = (22 * n + 27, 16 * n + 11);
    let mut reference = Planner::new(m.geo.cells());
    reference.plan(&m, start, 0, &[target as u32]);
    reference.finish();
    let mut aimed = Planner::new(m.geo.cells());
    aimed.plan(&m, start, 0, &[target as u32]);
    assert_eq!(aimed.cost_m(target, 0.05), reference.cost_m(target, 0.05));
    assert_eq!(aimed.path_to(target), reference.path_to(target));
}

#[test]
fn a_question_about_one_target_searches_only_toward_it() {
    let m = map(&[]);
    let n = m.geo.size;
    let start = m.geo.cell(0.0, 0.0).unwrap();
    let near = start + 2;
    let far = start + 14 * n;
    let mut p = Planner::new(m.geo.cells());
    p.plan(&m, start, 3, &[near as u32, far as u32]);
    assert_eq!(p.nearest(&[]), None);
    assert_eq!((p.search.d, p.order), (0, Order::Unaimed), "an empty question searches nothing");
    assert_eq!(p.nearest(&[near as u32]), Some(near as u32));
    assert!(matches!(p.order, Order::Aimed(_)), "the first question aims the search");
    // On open ground the cells whose cost + lower bound is the near target's cost are
    // the three on the straight line to it (Dijkstra's would be every cell within 2).
    let settled = p.cls.iter().filter(|&&c| c & SETTLED_BIT != 0).count();
    assert_eq!(settled, 3, "only the straight line to the near target is settled");
    assert_eq!(p.cls[p.local(far).unwrap()] & SETTLED_BIT, 0, "the far target is not settled yet");
    assert_eq!(p.cost_m(far, 0.05), Some(14.0 * 0.05));
    assert!(matches!(p.order, Order::Aimed(_)), "a question about another target goes on with the aimed search");
    // A cell that is not a target is answered by the reference search, from the start.
    assert!(p.cost_m(start + 3 * n, 0.05).is_some());
    assert_eq!(p.order, Order::Reference);
}
