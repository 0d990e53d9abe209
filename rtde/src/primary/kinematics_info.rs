//! ROBOT_STATE sub-package 5, KINEMATICS_INFO: the robot's own calibrated DH parameters
//! (URCL `kinematics_info.cpp`).
//!
//! # Format
//! ```text
//! u32 checksum[6] | f64 dh_theta[6] | f64 dh_a[6] | f64 dh_d[6] | f64 dh_alpha[6]
//! | u32 calibration_status   (2 = linearised / calibrated)
//! ```

use hp_arm::DhParams;

use crate::error::Result;
use crate::wire::{put_f64, put_u32, Reader};

/// The controller's kinematics calibration.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct KinematicsInfo {
    /// Per-joint checksums.
    pub checksum: [u32; 6],
    /// Joint offsets θ (rad).
    pub dh_theta: [f64; 6],
    /// Link lengths a (m).
    pub dh_a: [f64; 6],
    /// Link offsets d (m).
    pub dh_d: [f64; 6],
    /// Link twists α (rad).
    pub dh_alpha: [f64; 6],
    /// Calibration status (URCL reads a u32; the docs say u8).
    pub calibration_status: u32,
}

impl KinematicsInfo {
    /// The calibration as the arm crate's DH table (non-finite values are rejected).
    pub fn dh_params(&self) -> Result<DhParams> {
        let mut v = [0.0; 24];
        v[..6].copy_from_slice(&self.dh_theta);
        v[6..12].copy_from_slice(&self.dh_a);
        v[12..18].copy_from_slice(&self.dh_d);
        v[18..].copy_from_slice(&self.dh_alpha);
        Ok(DhParams::from_kinematics_info(&v)?)
    }

    /// The package a controller with this DH table sends (checksums zero, status 2).
    pub fn from_dh(dh: &DhParams) -> Self {
        let v = dh.to_kinematics_info();
        let take = |k: usize| -> [f64; 6] { std::array::from_fn(|i| v[k * 6 + i]) };
        Self {
            checksum: [0; 6],
            dh_theta: take(0),
            dh_a: take(1),
            dh_d: take(2),
            dh_alpha: take(3),
            calibration_status: 2,
        }
    }

    pub(crate) fn decode(r: &mut Reader<'_>) -> Result<Self> {
        const W: &str = "KINEMATICS_INFO";
        let mut checksum = [0u32; 6];
        for c in &mut checksum {
            *c = r.u32(W)?;
        }
        let mut six = || -> Result<[f64; 6]> {
            let mut a = [0.0; 6];
            for x in &mut a {
                *x = r.f64(W)?;
            }
            Ok(a)
        };
        let dh_theta = six()?;
        let dh_a = six()?;
        let dh_d = six()?;
        let dh_alpha = six()?;
        Ok(Self {
            checksum,
            dh_theta,
            dh_a,
            dh_d,
            dh_alpha,
            calibration_status: r.u32(W)?,
        })
    }

    pub(crate) fn encode(&self, o: &mut Vec<u8>) {
        self.checksum.iter().for_each(|c| put_u32(o, *c));
        for group in [&self.dh_theta, &self.dh_a, &self.dh_d, &self.dh_alpha] {
            group.iter().for_each(|x| put_f64(o, *x));
        }
        put_u32(o, self.calibration_status);
    }
}
