//! `cb robot inspect <URDF> [--tip LINK] [--q v1,v2,...] [--json]`.

use std::fmt::Write as _;
use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use cb_services::RobotModel;
use cb_services::kinematics::JointKind;
use clap::Subcommand;
use serde::Serialize;

#[derive(Debug, Subcommand)]
pub enum RobotCommand {
    /// Show a chain's joints with their limits, and the tip's pose and geometric Jacobian.
    Inspect {
        /// The URDF file.
        urdf: PathBuf,
        /// The tip link (default: the robot's only leaf link).
        #[arg(long)]
        tip: Option<String>,
        /// Joint values, comma-separated, one per moving joint of the chain (default: zeros).
        #[arg(long, allow_hyphen_values = true, value_name = "v1,v2,...")]
        q: Option<String>,
        /// Print JSON instead of a table.
        #[arg(long)]
        json: bool,
    },
}

pub fn run(command: RobotCommand) -> Result<()> {
    match command {
        RobotCommand::Inspect { urdf, tip, q, json } => {
            let report = inspect(&urdf, tip.as_deref(), q.as_deref())?;
            for warning in &report.warnings {
                eprintln!("warning: {warning}");
            }
            if json {
                println!("{}", serde_json::to_string_pretty(&report)?);
            } else {
                print!("{}", report.table());
            }
            Ok(())
        }
    }
}

#[derive(Debug, Serialize)]
struct Report {
    robot: String,
    base: String,
    tip: String,
    joints: Vec<JointRow>,
    q: Vec<f64>,
    pose: Pose,
    /// 6 rows (vx, vy, vz, wx, wy, wz), one column per joint, base frame.
    jacobian: Vec<Vec<f64>>,
    #[serde(skip)]
    warnings: Vec<String>,
}

#[derive(Debug, Serialize)]
struct JointRow {
    name: String,
    kind: JointKind,
    /// `null` when unbounded.
    lower: Option<f64>,
    upper: Option<f64>,
}

#[derive(Debug, Serialize)]
struct Pose {
    position: [f64; 3],
    /// `[w, x, y, z]`.
    quaternion: [f64; 4],
    /// Roll, pitch, yaw (URDF convention: about fixed x, then y, then z).
    rpy: [f64; 3],
}

fn parse_q(text: &str) -> Result<Vec<f64>> {
    text.split(',')
        .map(|v| {
            let v = v.trim();
            let x: f64 = v
                .parse()
                .with_context(|| format!("`{v}` is not a number"))?;
            if !x.is_finite() {
                bail!("joint value `{v}` is not finite");
            }
            Ok(x)
        })
        .collect()
}

fn inspect(urdf: &std::path::Path, tip: Option<&str>, q: Option<&str>) -> Result<Report> {
    let xml = std::fs::read_to_string(urdf)
        .with_context(|| format!("cannot read `{}`", urdf.display()))?;
    let model = RobotModel::from_urdf_str(&xml)?;
    let tip = match tip {
        Some(t) => t.to_string(),
        None => match model.leaves().as_slice() {
            [only] => only.to_string(),
            many => bail!(
                "the robot has {} leaf links ({}); choose the tip with --tip",
                many.len(),
                many.join(", ")
            ),
        },
    };
    let chain = model.chain(&tip)?;
    let q = match q {
        Some(text) => parse_q(text).context("bad --q")?,
        None => vec![0.0; chain.dof()],
    };
    let mut kin = chain.workspace();
    chain.compute(&q, &mut kin).context("bad --q")?;
    let warnings = chain
        .joints()
        .iter()
        .zip(&q)
        .filter(|(j, v)| j.range.clamp(**v) != **v)
        .map(|(j, v)| {
            format!(
                "{v} is outside the range of joint `{}` [{}, {}]",
                j.name,
                j.range.lower(),
                j.range.upper()
            )
        })
        .collect();
    let rot = kin.orientation();
    let (r, p, y) = rot.euler_angles();
    let bound = |v: f64| v.is_finite().then_some(v);
    let jac = kin.jacobian();
    Ok(Report {
        robot: model.name().to_string(),
        base: chain.base().to_string(),
        tip,
        joints: chain
            .joints()
            .iter()
            .map(|j| JointRow {
                name: j.name.clone(),
                kind: j.kind,
                lower: bound(j.range.lower()),
                upper: bound(j.range.upper()),
            })
            .collect(),
        pose: Pose {
            position: [kin.position().x, kin.position().y, kin.position().z],
            quaternion: [rot.w, rot.i, rot.j, rot.k],
            rpy: [r, p, y],
        },
        jacobian: (0..6)
            .map(|row| jac.row(row).iter().copied().collect())
            .collect(),
        q,
        warnings,
    })
}

impl Report {
    fn table(&self) -> String {
        let mut out = String::new();
        let n = self.joints.len();
        let _ = writeln!(
            out,
            "robot {}: chain {} -> {}, {n} moving joints",
            self.robot, self.base, self.tip
        );
        let width = self
            .joints
            .iter()
            .map(|j| j.name.len())
            .max()
            .unwrap_or(5)
            .max(5);
        let _ = writeln!(
            out,
            "  {:>2}  {:<width$}  {:<10}  {:>9}  {:>9}  {:>9}",
            "#", "joint", "type", "lower", "upper", "q"
        );
        let limit = |v: Option<f64>, inf: &str| v.map_or(inf.to_string(), |v| format!("{v:.4}"));
        for (i, (j, q)) in self.joints.iter().zip(&self.q).enumerate() {
            let kind = match j.kind {
                JointKind::Revolute => "revolute",
                JointKind::Continuous => "continuous",
                JointKind::Prismatic => "prismatic",
            };
            let _ = writeln!(
                out,
                "  {:>2}  {:<width$}  {kind:<10}  {:>9}  {:>9}  {q:>9.4}",
                i + 1,
                j.name,
                limit(j.lower, "-inf"),
                limit(j.upper, "inf"),
            );
        }
        let v = |xs: &[f64]| xs.iter().map(|x| format!("{x:>10.6}")).collect::<String>();
        let _ = writeln!(out, "tip pose in the {} frame", self.base);
        let _ = writeln!(out, "  position    {}", v(&self.pose.position));
        let _ = writeln!(out, "  rpy         {}", v(&self.pose.rpy));
        let _ = writeln!(
            out,
            "  quaternion  {}   (w x y z)",
            v(&self.pose.quaternion)
        );
        let _ = writeln!(
            out,
            "geometric Jacobian (6x{n}, {} frame, linear rows first)",
            self.base
        );
        for (label, row) in ["vx", "vy", "vz", "wx", "wy", "wz"]
            .iter()
            .zip(&self.jacobian)
        {
            let _ = writeln!(out, "  {label}  {}", v(row));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn joint_values_are_parsed_strictly() {
        assert_eq!(parse_q("0.1, -2,3e-1").unwrap(), vec![0.1, -2.0, 0.3]);
        assert!(parse_q("1,,2").is_err());
        assert!(
            parse_q("1,abc")
                .unwrap_err()
                .to_string()
                .contains("`abc` is not a number")
        );
        assert!(parse_q("nan").is_err());
        assert!(parse_q("inf").is_err());
    }

    #[test]
    fn unbounded_limits_serialize_as_null() {
        let row = JointRow {
            name: "yaw".into(),
            kind: JointKind::Continuous,
            lower: None,
            upper: None,
        };
        assert_eq!(
            serde_json::to_string(&row).unwrap(),
            r#"{"name":"yaw","kind":"continuous","lower":null,"upper":null}"#
        );
    }
}
