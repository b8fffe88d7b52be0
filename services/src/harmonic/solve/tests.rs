//! The march's depth rule, and open floors solved and replanned.

use super::*;
use crate::harmonic::maps;

#[test]
fn a_band_too_shallow_goes_as_deep_as_its_values_fall() {
    // Fallen to 1e-3 at depth 32: 1e-12 lies about four times as deep, and a quarter more.
    assert_eq!(deeper(32, 1e-3, 1e-12), 160);
    // Barely fallen (open space): far deeper at once.
    assert!(deeper(32, 0.5, 1e-12) > 1000);
    // Nearly fallen enough: still twice as deep.
    assert_eq!(deeper(32, 1e-11, 1e-12), 64);
    // Nothing to go by: twice as deep.
    assert_eq!(deeper(32, 0.0, 1e-12), 64);
    assert_eq!(deeper(32, 1.0, 1e-12), 64);
    assert_eq!(deeper(usize::MAX / 2, 0.5, 1e-12), u32::MAX as usize);
}

/// An open floor (a mobile base's 80 x 60 grid with scattered obstacles): its first band
/// feels the cut and the second takes the rest of the map at once, where doubling the depth
/// took two retries (4 bands and 46 cycles before, 3 and 29 now).
#[test]
fn an_open_floor_is_solved_deeper_once() {
    let grid = maps::scattered(Dims::new_2d(80, 60).unwrap(), 0.05, 3).unwrap();
    let potential = solve(&grid, &SolverConfig::default(), None).unwrap();
    let stats = potential.stats();
    assert_eq!(stats.eliminated_bands, 0, "open space is multigrid's");
    assert_eq!(stats.bands, 3, "{stats:?}");
    assert!(stats.work < 2.0, "{stats:?}");
    // The first band is left once its values next to the cut are known to be far above it.
    assert!(stats.cycles <= 30, "{stats:?}");
    assert_eq!(potential.usable_fraction(), 1.0);
}

/// A replan after the goal moved a cell (a sensed ball drifting) starts its first band as
/// deep as the last solve's had to be, and agrees with a cold solve.
#[test]
fn a_moved_goal_is_replanned_as_deep_as_before() {
    let floor = maps::scattered(Dims::new_2d(80, 60).unwrap(), 0.05, 3).unwrap();
    let dims = floor.dims();
    let free: Vec<CellState> = floor
        .cells()
        .iter()
        .map(|&c| {
            if c == CellState::Goal {
                CellState::Free
            } else {
                c
            }
        })
        .collect();
    let with_goal = |x: usize| {
        let i = dims.index(crate::harmonic::Cell::xy(x, 30)).unwrap();
        assert_eq!(free[i], CellState::Free);
        let mut cells = free.clone();
        cells[i] = CellState::Goal;
        Grid::new(dims, cells).unwrap()
    };
    let config = SolverConfig::default();
    let before = solve(&with_goal(52), &config, None).unwrap();
    let moved = with_goal(53);
    let cold = solve(&moved, &config, None).unwrap();
    let warm = solve(&moved, &config, Some(&before)).unwrap();
    assert!(
        warm.stats().bands < cold.stats().bands,
        "{:?} against {:?}",
        warm.stats(),
        cold.stats()
    );
    for (w, c) in warm.values().iter().zip(cold.values()) {
        assert!(
            w == c || (w - c).abs() <= 1e-6 * (1.0 + c.abs()),
            "{w} against {c}"
        );
    }
}

/// The plan's entries come back from the other core numbered: the plan takes them in order
/// whatever order they arrive in, and ends before the first one lost (a chore dropped by a
/// helper thread that panicked), so what it keeps is a prefix of the march's bands.
#[test]
fn recorded_bands_enter_the_plan_in_order_and_stop_at_one_lost() {
    let entry = |phi_ref: f64| {
        PendingBand {
            phi_ref,
            cells: vec![3, 1, 2],
            accepted: vec![true, true, false],
            inputs: vec![0],
            factor: super::super::eliminate::Factor::default(),
        }
        .into_planned()
    };
    let mut recorder = Recorder::new();
    let sender = recorder.sender.clone().unwrap();
    for k in [2, 0, 1, 4] {
        sender.send((k, entry(k as f64))).unwrap();
    }
    drop(sender);
    let mut plan = Plan::default();
    recorder.finish(&mut plan);
    let refs: Vec<f64> = plan.bands.iter().map(|b| b.phi_ref).collect();
    assert_eq!(refs, [0.0, 1.0, 2.0], "band 3 was lost: 4 is left out");

    // Recorded through an eliminator whose helper has not started (no band split yet): done
    // here at once, in order.
    let mut recorder = Recorder::new();
    let mut eliminator = Eliminator::default();
    for k in 0..3 {
        recorder.record(
            PendingBand {
                phi_ref: f64::from(k),
                cells: vec![1, 2],
                accepted: vec![true, false],
                inputs: vec![0],
                factor: super::super::eliminate::Factor::default(),
            },
            &mut eliminator,
        );
    }
    let mut plan = Plan::default();
    recorder.finish(&mut plan);
    let refs: Vec<f64> = plan.bands.iter().map(|b| b.phi_ref).collect();
    assert_eq!(refs, [0.0, 1.0, 2.0]);
    assert_eq!(plan.bands[2].accepted, [true, false]);
}

/// A plan says whether its solve reached every free cell. A replan from such a potential
/// admits the new grid's free cells without reading the old values; one from a potential with
/// a free cell cut off reads them, and leaves that cell unreached. Both agree with a cold
/// solve.
#[test]
fn a_replan_reads_the_old_values_only_where_a_cell_was_cut_off() {
    let grid = maps::maze(Dims::new_2d(128, 128).unwrap(), 3, 1, 22).unwrap();
    let dims = grid.dims();
    let config = SolverConfig::default();
    let free: Vec<usize> = (0..dims.len())
        .filter(|&i| grid.cells()[i] == CellState::Free)
        .collect();
    let blocked = |grid: &Grid, cells: &[usize]| {
        let mut g = grid.clone();
        for &i in cells {
            g.set(dims.cell(i).unwrap(), CellState::Obstacle).unwrap();
        }
        g
    };
    let agree = |warm: &Potential, cold: &Potential| {
        for (w, c) in warm.values().iter().zip(cold.values()) {
            assert!(
                w == c || (w - c).abs() <= 1e-9 * c.abs().max(1.0),
                "{w} against {c}"
            );
        }
    };
    let before = solve(&grid, &config, None).unwrap();
    assert!(before.plan().reached_every_free_cell);

    // A free cell walled in on every side: never reached.
    let pocket = free[free.len() / 2];
    let mut walls = Vec::new();
    dims.for_each_neighbour(pocket, |_, j| walls.push(j));
    let walled = blocked(&grid, &walls);
    let cut_off = solve(&walled, &config, Some(&before)).unwrap();
    assert!(cut_off.values()[pocket].is_infinite());
    assert!(!cut_off.plan().reached_every_free_cell);
    agree(&cut_off, &solve(&walled, &config, None).unwrap());

    // One more obstacle, far from the pocket, replanned from each.
    let far = *free
        .iter()
        .find(|&&i| !walls.contains(&i) && i != pocket && i > pocket + 10 * 128)
        .unwrap();
    for old in [&before, &cut_off] {
        let changed = blocked(old.grid(), &[far]);
        let warm = solve(&changed, &config, Some(old)).unwrap();
        assert!(warm.stats().reused_bands > 0, "{:?}", warm.stats());
        agree(&warm, &solve(&changed, &config, None).unwrap());
    }
}
