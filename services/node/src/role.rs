//! The roles a launch entry plays in the stack: one enum, so a new role is a compile error at
//! every place that must handle it.

use shm_types::ProducerKind;

/// What a process is to the stack (a launch entry's `role:`).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Deserialize)]
pub enum Role {
    /// The robot's hardware: owns the clock, publishes sensors and ground truth.
    Sim,
    Estimator,
    /// The upper controller; the one role that can be hot-swapped.
    Planner,
    /// The bottom controller: joint torques.
    Vmc,
}

impl Role {
    pub const ALL: [Role; 4] = [Role::Sim, Role::Estimator, Role::Planner, Role::Vmc];

    /// The name a launch file gives it.
    pub fn name(self) -> &'static str {
        match self {
            Role::Sim => "sim",
            Role::Estimator => "estimator",
            Role::Planner => "planner",
            Role::Vmc => "vmc",
        }
    }

    pub fn from_name(name: &str) -> Option<Role> {
        Role::ALL.into_iter().find(|r| r.name() == name)
    }

    /// The project's binary for it, beside the supervisor.
    pub fn binary(self) -> &'static str {
        match self {
            Role::Sim => "sim_process",
            Role::Estimator => "estimator",
            Role::Planner => "planner",
            Role::Vmc => "vmc",
        }
    }

    /// Its samples' producer kind on the wire.
    pub fn kind(self) -> ProducerKind {
        match self {
            Role::Sim => ProducerKind::Sim,
            Role::Estimator => ProducerKind::Estimator,
            Role::Planner => ProducerKind::Planner,
            Role::Vmc => ProducerKind::Vmc,
        }
    }

    /// The role whose samples carry `kind` (the supervisor's own and unknown ones have none).
    pub fn of_kind(kind: ProducerKind) -> Option<Role> {
        Role::ALL.into_iter().find(|r| r.kind() == kind)
    }

    /// Whether its process takes a `config` file (checked with `--check-config`).
    pub fn takes_config(self) -> bool {
        !matches!(self, Role::Sim)
    }

    /// The known roles' names, for error messages.
    pub fn names() -> String {
        Role::ALL.map(Role::name).join(", ")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_role_reads_back_from_its_name() {
        for r in Role::ALL {
            assert_eq!(Role::from_name(r.name()), Some(r));
        }
        assert_eq!(Role::from_name("vmcc"), None);
    }
}
