//! The robot: its description ([`RobotDescription`], read from `configs/robots/*.ron`) and the
//! analytic kinematics of its legs ([`LegKinematics`]): the paper's eq. (1)–(3), derived for the
//! geometry actually modelled (hip roll about body x, a lateral offset to the thigh, hip pitch and
//! knee about y), not copied from the printed forms.

mod description;
mod kinematics;
pub mod leg_gait;
pub mod urdf;

pub use description::{
    Home, JointLimit, JointLimits, LegGeometry, LinkInertia, RobotDescription, TrunkDescription,
    Visual,
};
pub use kinematics::{IkError, Kinematics, LegKinematics};
