//! The simulation as a [`Robot`]: its typed resources, the readings of its last step, its
//! effectors' states (written in place for a frame or snapshot read before) and position
//! commands, its kinematics, worlds and picture.

use std::sync::Arc;

use cb_actors::contract::{ChainLinks, EffectorStatus, Range, RobotKinematics, Scene};
use cb_actors::robot::CommandError;
use cb_actors::{Robot, Sensed};
use cb_services::kinematics::Chain;
use cb_services::math::Point3;
use cb_services::resource::Resource;
use cb_services::world;
use cb_services::{ResourceName, ResourceSet, Role};

use super::{Effector, Sim, check};

impl Sim {
    /// Writes effector `e`'s state into `out`, in place (nothing allocated where `out` has room).
    fn status_into(&self, e: &Effector, out: &mut EffectorStatus) {
        if out.ty != e.ty {
            out.ty.clone_from(&e.ty);
        }
        let joints = e.joints.iter().map(|&j| &self.joints[j]);
        out.position.clear();
        out.position.extend(joints.clone().map(|j| j.q));
        out.ranges.clear();
        out.ranges
            .extend(joints.clone().map(|j| Range::from_range(&j.range)));
        out.target.clear();
        out.target.extend(joints.map(|j| j.target));
        out.holding = e.holding;
        out.watchdog = self.config.watchdog;
        out.time = self.time();
    }
}

impl Robot for Sim {
    fn resources(&self) -> ResourceSet {
        let mut set = ResourceSet::new();
        for e in &self.effectors {
            set.add(Resource::new(e.name.clone(), Role::Effector, e.ty.clone()))
                .expect("effector names are distinct");
        }
        for s in &self.sensors {
            set.add(Resource::new(s.name.clone(), s.role, s.ty.clone()))
                .expect("sensor names are distinct");
        }
        for s in &self.sensors {
            for &e in &s.maps {
                set.declare_jacobian(&s.name, &self.effectors[e].name)
                    .expect("both were added");
            }
        }
        set
    }

    fn time(&self) -> f64 {
        self.steps as f64 * self.config.dt
    }

    fn sense(&self, sensor: &ResourceName) -> Option<Sensed> {
        self.reading(sensor.as_str()).cloned()
    }

    fn sense_into(&self, sensor: &ResourceName, out: &mut Sensed) -> bool {
        self.reading(sensor.as_str())
            .map(|reading| out.clone_from(reading))
            .is_some()
    }

    fn effector(&self, name: &ResourceName) -> Option<EffectorStatus> {
        let e = self.effectors.iter().find(|e| &e.name == name)?;
        let mut status = EffectorStatus {
            ty: e.ty.clone(),
            position: Vec::new(),
            ranges: Vec::new(),
            target: Vec::new(),
            holding: false,
            watchdog: 0.0,
            time: 0.0,
        };
        self.status_into(e, &mut status);
        Some(status)
    }

    fn effector_into(&self, name: &ResourceName, out: &mut EffectorStatus) -> bool {
        let Some(e) = self.effectors.iter().find(|e| &e.name == name) else {
            return false;
        };
        self.status_into(e, out);
        true
    }

    fn command(&mut self, effector: &ResourceName, position: &[f64]) -> Result<(), CommandError> {
        let now = self.time();
        let e = self
            .effectors
            .iter_mut()
            .find(|e| &e.name == effector)
            .ok_or_else(|| CommandError::NoEffector(effector.clone()))?;
        check(e, position)?;
        for (&j, &v) in e.joints.iter().zip(position) {
            self.joints[j].target = self.joints[j].range.clamp(v);
        }
        e.last_command = Some(now);
        e.holding = false;
        Ok(())
    }

    fn kinematics(&self) -> Option<RobotKinematics> {
        let chains = self
            .model
            .effectors()
            .iter()
            .filter_map(|e| {
                let (base, tip) = e.chain.clone()?;
                Some((e.name.clone(), ChainLinks { base, tip }))
            })
            .collect();
        Some(RobotKinematics {
            urdf: self.model.urdf_text().to_string(),
            chains,
        })
    }

    fn chain(&self, effector: &ResourceName) -> Option<Arc<Chain>> {
        self.chains
            .iter()
            .find(|(n, _)| n == effector)
            .map(|(_, c)| Arc::clone(c))
    }

    fn occupancy(&self, sensor: &ResourceName) -> Option<Arc<world::Occupancy>> {
        Sim::occupancy(self, sensor.as_str()).cloned()
    }

    fn planning_revision(&self) -> u64 {
        self.planning_revision
    }

    fn move_body(&mut self, body: &str, position: [f64; 3]) -> Result<(), String> {
        self.world_mut()
            .move_to(body, Point3::from(position))
            .map_err(|e| e.to_string())
    }

    fn scene(&self) -> Option<Scene> {
        Some(self.picture())
    }
}
