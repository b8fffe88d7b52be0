//! `cb plan --map FILE --goal X,Y [--start X,Y] [--out FILE.png] [--json]`: a harmonic-function
//! plan on a 2D occupancy map; `cb plan --scene FILE --goal X,Y,Z [--start X,Y,Z] ...`: the same
//! in 3D, on the grid a scene file's `plan` section lays over its bodies (see `scene`), with
//! points in metres and the picture a horizontal slice through the goal.
//!
//! Maps are images, as ROS `map_server` reads them: PGM or PNG (any colour depth, turned to grey).
//! A pixel's occupancy is its darkness, `(255 - grey) / 255`: above `--occupied` (0.65) it is an
//! obstacle, below `--free` (0.196) free, and in between unknown, which counts as an obstacle
//! (`--unknown occupied`, the default: a plan never crosses space nobody has seen) or as free. Coordinates are cells: `x` the column from the left,
//! `y` the row from the top.

use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::{Context, Result, bail};
use cb_services::harmonic::{
    self, Cell, Dims, Grid, GridFrame, HarmonicError, Potential, SolverConfig,
};
use cb_services::math::Point3;
use clap::Args;
use serde::Serialize;

#[derive(Debug, Args)]
#[command(group(clap::ArgGroup::new("source").required(true).args(["map", "scene"])))]
pub struct PlanArgs {
    /// The occupancy map: a PGM or PNG image, dark = occupied.
    #[arg(long)]
    map: Option<PathBuf>,
    /// A 3D scene file (JSON: bodies and a `plan` section with the grid).
    #[arg(long)]
    scene: Option<PathBuf>,
    /// The goal: a cell X,Y on a map, a point X,Y,Z in metres in a scene.
    #[arg(long, value_name = "X,Y[,Z]", allow_hyphen_values = true)]
    goal: String,
    /// A start (cell or point, as the goal): plan the path of steepest descent from it.
    #[arg(long, value_name = "X,Y[,Z]", allow_hyphen_values = true)]
    start: Option<String>,
    /// Write a picture of the potential (and the path) to this PNG file.
    #[arg(long, value_name = "FILE.png")]
    out: Option<PathBuf>,
    /// Print JSON instead of text.
    #[arg(long)]
    json: bool,
    /// Darkness above which a pixel is occupied.
    #[arg(long, default_value_t = 0.65)]
    occupied: f64,
    /// Darkness below which a pixel is free (between the two: unknown).
    #[arg(long, default_value_t = 0.196)]
    free: f64,
    /// What unknown pixels count as.
    #[arg(long, value_enum, default_value_t = Unknown::Occupied)]
    unknown: Unknown,
}

#[derive(Clone, Copy, Debug, PartialEq, Eq, clap::ValueEnum)]
enum Unknown {
    Occupied,
    Free,
}

#[derive(Debug, Serialize)]
struct Report {
    map: String,
    width: usize,
    height: usize,
    free_cells: usize,
    goal: [usize; 2],
    #[serde(flatten)]
    solution: Solution,
    #[serde(skip_serializing_if = "Option::is_none")]
    path: Option<PathReport>,
}

/// How a solve went, the same for maps and scenes.
#[derive(Debug, Serialize)]
struct Solution {
    solve_seconds: f64,
    residual: f64,
    relative_residual: f64,
    /// Fraction of free cells connected to the goal whose gradient points downhill.
    usable_gradient: f64,
    /// The largest finite potential, `-ln(1 - u)`: how far below `f64`'s range plain `u` would be.
    max_potential: f64,
}

impl Solution {
    fn of(potential: &Potential, solve_seconds: f64) -> Self {
        Self {
            solve_seconds,
            residual: potential.residual(),
            relative_residual: potential.relative_residual(),
            usable_gradient: potential.usable_fraction(),
            max_potential: potential
                .values()
                .iter()
                .copied()
                .filter(|p| p.is_finite())
                .fold(0.0, f64::max),
        }
    }

    fn print(&self) {
        println!(
            "solved in {:.3} s: residual {:.2e} (relative {:.2e})",
            self.solve_seconds, self.residual, self.relative_residual
        );
        println!(
            "usable gradient in {:.2}% of the reachable free cells; potential up to {:.1}",
            100.0 * self.usable_gradient,
            self.max_potential
        );
    }
}

#[derive(Debug, Serialize)]
struct PathReport {
    start: [usize; 2],
    /// Cells from start to goal.
    cells: Vec<[usize; 2]>,
    /// Euclidean length in cells.
    length: f64,
}

fn parse_cell(text: &str, what: &str) -> Result<Cell> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let [x, y] = parts.as_slice() else {
        bail!("{what} `{text}` must be two cell coordinates X,Y");
    };
    let coord = |s: &str| -> Result<usize> {
        s.parse().with_context(|| {
            format!("{what} `{text}`: `{s}` is not a cell coordinate (a whole number from 0)")
        })
    };
    Ok(Cell::xy(coord(x)?, coord(y)?))
}

/// Reads a map into an occupancy grid (`true` = obstacle), in `Dims::index` order.
fn read_map(path: &Path, occupied: f64, free: f64, unknown: Unknown) -> Result<(Dims, Vec<bool>)> {
    if !(0.0..=1.0).contains(&free) || !(0.0..=1.0).contains(&occupied) || free > occupied {
        bail!("thresholds must satisfy 0 <= --free <= --occupied <= 1, got {free} and {occupied}");
    }
    let image = image::ImageReader::open(path)
        .with_context(|| format!("cannot read map `{}`", path.display()))?
        .with_guessed_format()
        .with_context(|| format!("cannot read map `{}`", path.display()))?
        .decode()
        .with_context(|| format!("`{}` is not a PGM or PNG image", path.display()))?
        .into_luma8();
    let (w, h) = (image.width() as usize, image.height() as usize);
    let dims = Dims::new_2d(w, h).with_context(|| format!("map `{}`", path.display()))?;
    let mut occ = vec![true; dims.len()];
    for (x, y, pixel) in image.enumerate_pixels() {
        let darkness = (255.0 - f64::from(pixel.0[0])) / 255.0;
        let cell = Cell::xy(x as usize, y as usize);
        let i = dims
            .index(cell)
            .expect("pixels lie inside the map's own dims");
        occ[i] = match unknown {
            Unknown::Occupied => darkness >= free,
            Unknown::Free => darkness > occupied,
        };
    }
    Ok((dims, occ))
}

fn describe(e: HarmonicError, what: &str) -> anyhow::Error {
    match e {
        HarmonicError::OutOfBounds { cell } => {
            anyhow::anyhow!("{what} {} is outside the map", xy(cell))
        }
        HarmonicError::GoalInObstacle { cell } | HarmonicError::InObstacle { cell } => {
            anyhow::anyhow!(
                "{what} {} is inside an obstacle (or unknown space)",
                xy(cell)
            )
        }
        HarmonicError::Unreachable { cell } => {
            anyhow::anyhow!("no path: {what} {} is cut off from the goal", xy(cell))
        }
        other => anyhow::Error::new(other).context(format!("planning failed at the {what}")),
    }
}

fn xy(cell: Cell) -> String {
    let [x, y, _] = cell.coords();
    format!("({x}, {y})")
}

pub fn run(args: PlanArgs) -> Result<()> {
    match (&args.map, &args.scene) {
        (Some(map), None) => run_map(&args, map),
        (None, Some(scene)) => run_scene(&args, scene),
        _ => bail!("give one of --map (a 2D occupancy image) and --scene (a 3D scene file)"),
    }
}

fn run_map(args: &PlanArgs, map: &Path) -> Result<()> {
    let (dims, occ) = read_map(map, args.occupied, args.free, args.unknown)?;
    let goal = parse_cell(&args.goal, "goal")?;
    let start = args
        .start
        .as_deref()
        .map(|s| parse_cell(s, "start"))
        .transpose()?;
    if let Some(s) = start {
        match dims.index(s) {
            None => bail!("start {} is outside the map", xy(s)),
            Some(i) if occ[i] => bail!("start {} is inside an obstacle (or unknown space)", xy(s)),
            Some(_) => {}
        }
    }
    let grid = Grid::from_occupancy(dims, &occ, &[goal]).map_err(|e| describe(e, "goal"))?;
    let clock = Instant::now();
    let potential =
        harmonic::solve(&grid, &SolverConfig::default(), None).context("the solver failed")?;
    let solve_seconds = clock.elapsed().as_secs_f64();
    let path = match start {
        Some(s) => Some(potential.descend(s).map_err(|e| describe(e, "start"))?),
        None => None,
    };
    if let Some(out) = &args.out {
        picture(&potential, path.as_deref(), 0, out)?;
    }
    let flat = |c: &Cell| {
        let [x, y, _] = c.coords();
        [x, y]
    };
    let [w, h, _] = dims.shape();
    let report = Report {
        map: map.display().to_string(),
        width: w,
        height: h,
        free_cells: occ.iter().filter(|o| !**o).count(),
        goal: flat(&goal),
        solution: Solution::of(&potential, solve_seconds),
        path: path.map(|cells| PathReport {
            start: flat(&cells[0]),
            length: cells
                .windows(2)
                .map(|p| {
                    let (a, b) = (p[0].coords(), p[1].coords());
                    let d = |i: usize| a[i] as f64 - b[i] as f64;
                    (d(0).powi(2) + d(1).powi(2)).sqrt()
                })
                .sum(),
            cells: cells.iter().map(flat).collect(),
        }),
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        println!(
            "map {} ({}x{}, {} free cells), goal ({}, {})",
            report.map, w, h, report.free_cells, report.goal[0], report.goal[1]
        );
        report.solution.print();
        match &report.path {
            Some(p) => println!(
                "path from ({}, {}): {} cells, length {:.1}",
                p.start[0],
                p.start[1],
                p.cells.len(),
                p.length
            ),
            None => println!("no start given: no path"),
        }
        if let Some(out) = &args.out {
            println!("picture written to {}", out.display());
        }
    }
    Ok(())
}

#[derive(Debug, Serialize)]
struct SceneReport {
    scene: String,
    /// Cells along x, y and z.
    shape: [usize; 3],
    cell: f64,
    margin: f64,
    occupied_cells: usize,
    goal: [f64; 3],
    #[serde(flatten)]
    solution: Solution,
    #[serde(skip_serializing_if = "Option::is_none")]
    path: Option<ScenePath>,
}

#[derive(Debug, Serialize)]
struct ScenePath {
    start: [f64; 3],
    /// Cell centres from the start's cell to the goal's, metres.
    points: Vec<[f64; 3]>,
    length: f64,
}

fn parse_point(text: &str, what: &str) -> Result<Point3<f64>> {
    let parts: Vec<&str> = text.split(',').map(str::trim).collect();
    let [x, y, z] = parts.as_slice() else {
        bail!("{what} `{text}` must be a point X,Y,Z in metres");
    };
    let coord = |s: &str| -> Result<f64> {
        let v: f64 = s
            .parse()
            .with_context(|| format!("{what} `{text}`: `{s}` is not a number"))?;
        anyhow::ensure!(v.is_finite(), "{what} `{text}`: `{s}` is not finite");
        Ok(v)
    };
    Ok(Point3::new(coord(x)?, coord(y)?, coord(z)?))
}

fn run_scene(args: &PlanArgs, path: &Path) -> Result<()> {
    let scene = crate::scene::load(path)?;
    let plan = scene.plan.with_context(|| {
        format!(
            "scene `{}` has no `plan` section: give the grid's `min`, `max`, `cell` and `margin`",
            path.display()
        )
    })?;
    let frame =
        GridFrame::volume_covering(Point3::from(plan.min), Point3::from(plan.max), plan.cell)
            .context("the scene's `plan` section")?;
    let occupancy = scene
        .world
        .occupancy(frame, plan.margin)
        .context("cannot lay the grid over the scene")?;
    let goal = parse_point(&args.goal, "goal")?;
    let start = args
        .start
        .as_deref()
        .map(|s| parse_point(s, "start"))
        .transpose()?;
    let start_cell = match start {
        Some(p) => {
            let cell = frame
                .cell_of(&p)
                .with_context(|| format!("start {p:?} is outside the grid"))?;
            if occupancy.is_occupied(cell) == Some(true) {
                bail!(
                    "start {:?} is inside an obstacle (inflated by {} m)",
                    [p.x, p.y, p.z],
                    plan.margin
                );
            }
            Some(cell)
        }
        None => None,
    };
    let clock = Instant::now();
    let field = occupancy.plan(&[goal], &SolverConfig::default())?;
    let solve_seconds = clock.elapsed().as_secs_f64();
    let potential = field.potential();
    let cells = match start_cell {
        Some(c) => Some(potential.descend(c).map_err(|e| describe(e, "start"))?),
        None => None,
    };
    if let Some(out) = &args.out {
        let layer = frame.cell_of(&goal).map_or(0, |c| c.coords()[2]);
        picture(potential, cells.as_deref(), layer, out)?;
    }
    let at = |c: &Cell| {
        let p = frame.centre(*c).expect("path cells lie in the grid");
        [p.x, p.y, p.z]
    };
    let report = SceneReport {
        scene: path.display().to_string(),
        shape: frame.dims().shape(),
        cell: plan.cell,
        margin: plan.margin,
        occupied_cells: occupancy.occupied_count(),
        goal: [goal.x, goal.y, goal.z],
        solution: Solution::of(potential, solve_seconds),
        path: cells.map(|cells| {
            let points: Vec<[f64; 3]> = cells.iter().map(at).collect();
            let length = points
                .windows(2)
                .map(|w| {
                    ((w[0][0] - w[1][0]).powi(2)
                        + (w[0][1] - w[1][1]).powi(2)
                        + (w[0][2] - w[1][2]).powi(2))
                    .sqrt()
                })
                .sum();
            let s = start.expect("a path has a start");
            ScenePath {
                start: [s.x, s.y, s.z],
                points,
                length,
            }
        }),
    };
    if args.json {
        println!("{}", serde_json::to_string_pretty(&report)?);
    } else {
        let [nx, ny, nz] = report.shape;
        println!(
            "scene {} ({nx}x{ny}x{nz} cells of {} m, margin {} m, {} occupied), goal {:?}",
            report.scene, report.cell, report.margin, report.occupied_cells, report.goal
        );
        report.solution.print();
        match &report.path {
            Some(p) => println!(
                "path from {:?}: {} cells, length {:.3} m",
                p.start,
                p.points.len(),
                p.length
            ),
            None => println!("no start given: no path"),
        }
        if let Some(out) = &args.out {
            println!(
                "picture (the slice through the goal) written to {}",
                out.display()
            );
        }
    }
    Ok(())
}

/// The potential as a picture: free cells shaded by the rank of their potential (dark near the
/// goal, light far away — ranks, because the potential spans thousands of natural-log units),
/// obstacles black, cells cut off from the goal dark red, the path red, the goal green.
fn picture(potential: &Potential, path: Option<&[Cell]>, layer: usize, out: &Path) -> Result<()> {
    let grid = potential.grid();
    let dims = grid.dims();
    let [w, h, _] = dims.shape();
    let values = potential.values();
    let mut order: Vec<usize> = (0..values.len())
        .filter(|&i| values[i].is_finite())
        .collect();
    order.sort_by(|&a, &b| values[a].total_cmp(&values[b]));
    let mut rank = vec![f64::NAN; values.len()];
    let last = order.len().saturating_sub(1).max(1) as f64;
    for (r, &i) in order.iter().enumerate() {
        rank[i] = r as f64 / last;
    }
    let mut img = image::RgbImage::new(w as u32, h as u32);
    for (i, state) in grid.cells().iter().enumerate() {
        let [x, y, z] = dims.cell(i).expect("index inside the grid").coords();
        if z != layer {
            continue;
        }
        let colour = match state {
            harmonic::CellState::Obstacle => [0, 0, 0],
            harmonic::CellState::Goal => [0, 200, 0],
            _ if rank[i].is_nan() => [90, 0, 0],
            _ => shade(rank[i]),
        };
        img.put_pixel(x as u32, y as u32, image::Rgb(colour));
    }
    for c in path.unwrap_or_default() {
        let [x, y, _] = c.coords();
        img.put_pixel(x as u32, y as u32, image::Rgb([230, 30, 30]));
    }
    img.save_with_format(out, image::ImageFormat::Png)
        .with_context(|| format!("cannot write the picture `{}`", out.display()))
}

/// A blue-to-yellow ramp for `t` in [0, 1].
fn shade(t: f64) -> [u8; 3] {
    const STOPS: [[f64; 3]; 4] = [
        [30.0, 30.0, 110.0],
        [40.0, 120.0, 160.0],
        [120.0, 200.0, 110.0],
        [250.0, 230.0, 90.0],
    ];
    let t = t.clamp(0.0, 1.0) * (STOPS.len() - 1) as f64;
    let i = (t.floor() as usize).min(STOPS.len() - 2);
    let f = t - i as f64;
    let mix = |k: usize| (STOPS[i][k] + (STOPS[i + 1][k] - STOPS[i][k]) * f).round() as u8;
    [mix(0), mix(1), mix(2)]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cells_parse_strictly() {
        assert_eq!(parse_cell("3, 4", "goal").unwrap(), Cell::xy(3, 4));
        for bad in ["3", "3,4,5", "-1,2", "a,b", "1.5,2", ""] {
            assert!(parse_cell(bad, "goal").is_err(), "{bad}");
        }
    }

    proptest::proptest! {
        #![proptest_config(proptest::test_runner::Config {
            cases: 128,
            rng_seed: proptest::test_runner::RngSeed::Fixed(0x3A9),
            failure_persistence: None,
            ..proptest::test_runner::Config::default()
        })]

        /// Hostile map files (issue 17): a PGM with its header or pixels changed, or cut short,
        /// is read or refused with a reason, never a panic.
        #[test]
        fn mutated_maps_are_read_or_refused(
            edits in proptest::collection::vec(
                proptest::prelude::any::<(proptest::sample::Index, u8)>(),
                0..6,
            ),
            cut in proptest::prelude::any::<proptest::sample::Index>(),
            ascii in proptest::prelude::any::<bool>(),
        ) {
            let seed: Vec<u8> = if ascii {
                b"P2\n4 3\n255\n0 255 255 0\n255 0 0 255\n0 0 255 255\n".to_vec()
            } else {
                [&b"P5\n4 3\n255\n"[..], &[0, 255, 255, 0, 255, 0, 0, 255, 0, 0, 255, 255]].concat()
            };
            let mut bytes = seed[..cut.index(seed.len() + 1)].to_vec();
            for (at, byte) in edits {
                if !bytes.is_empty() {
                    let i = at.index(bytes.len());
                    bytes[i] = byte;
                }
            }
            let path = std::env::temp_dir().join(format!("cb-map-{}.pgm", std::process::id()));
            std::fs::write(&path, &bytes).unwrap();
            let read = read_map(&path, 0.65, 0.2, Unknown::Occupied);
            let _ = std::fs::remove_file(&path);
            if let Err(e) = read {
                let reason = format!("{e:#}");
                proptest::prop_assert!(!reason.is_empty());
            }
        }
    }

    #[test]
    fn the_ramp_spans_dark_to_light() {
        assert_eq!(shade(0.0), [30, 30, 110]);
        assert_eq!(shade(1.0), [250, 230, 90]);
        assert_eq!(shade(f64::NAN.max(0.5)), shade(0.5));
    }
}
