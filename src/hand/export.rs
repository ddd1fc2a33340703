//! Hand kinematics export (filled in below).
