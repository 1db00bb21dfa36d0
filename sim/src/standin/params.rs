//! The stand-in's parameters: the ArduPilot names the bench sets, with ArduPilot's defaults
//! and ranges. A value outside the range is refused (the old value is sent back); an unknown
//! name gets no answer, as ArduPilot does.

/// (name, default, min, max)
const TABLE: &[(&str, f32, f32, f32)] = &[
    ("VISO_TYPE", 0.0, 0.0, 3.0),
    ("VISO_DELAY_MS", 10.0, 0.0, 250.0),
    ("VISO_POS_M_NSE", 0.2, 0.0, 10.0),
    ("VISO_VEL_M_NSE", 0.1, 0.0, 5.0),
    ("VISO_YAW_M_NSE", 0.2, 0.0, 1.5),
    ("VISO_QUAL_MIN", 0.0, -1.0, 100.0),
    ("EK3_SRC1_POSXY", 3.0, 0.0, 6.0),
    ("EK3_SRC1_VELXY", 3.0, 0.0, 6.0),
    ("EK3_SRC1_POSZ", 1.0, 0.0, 6.0),
    ("EK3_SRC1_VELZ", 3.0, 0.0, 6.0),
    ("EK3_SRC1_YAW", 1.0, 0.0, 6.0),
    ("GPS1_TYPE", 1.0, 0.0, 26.0),
    ("ARMING_CHECK", 1.0, 0.0, 1048575.0),
    ("FRAME_CLASS", 1.0, 1.0, 1.0),
    ("FRAME_TYPE", 1.0, 1.0, 1.0),
    ("MOT_THST_HOVER", 0.35, 0.125, 0.6875),
    ("MOT_THST_EXPO", 0.65, -1.0, 1.0),
    ("MOT_SPIN_ARM", 0.10, 0.0, 0.2),
    ("MOT_SPIN_MIN", 0.15, 0.0, 0.3),
    ("MOT_SPIN_MAX", 0.95, 0.9, 1.0),
    ("MOT_PWM_MIN", 1000.0, 0.0, 2000.0),
    ("MOT_PWM_MAX", 2000.0, 0.0, 2000.0),
    ("PSC_POSXY_P", 1.0, 0.5, 2.0),
    ("PSC_VELXY_P", 2.0, 0.1, 6.0),
    ("PSC_VELXY_I", 1.0, 0.02, 1.0),
    ("PSC_VELXY_D", 0.5, 0.0, 1.0),
    ("PSC_POSZ_P", 1.0, 1.0, 3.0),
    ("PSC_VELZ_P", 5.0, 1.0, 8.0),
    ("PSC_VELZ_I", 2.0, 0.0, 10.0),
    ("ATC_ANG_RLL_P", 4.5, 3.0, 12.0),
    ("ATC_ANG_PIT_P", 4.5, 3.0, 12.0),
    ("ATC_ANG_YAW_P", 4.5, 3.0, 12.0),
    ("ATC_RAT_RLL_P", 0.08, 0.01, 0.5),
    ("ATC_RAT_RLL_I", 0.08, 0.01, 2.0),
    ("ATC_RAT_RLL_D", 0.002, 0.0, 0.05),
    ("ATC_RAT_PIT_P", 0.08, 0.01, 0.5),
    ("ATC_RAT_PIT_I", 0.08, 0.01, 2.0),
    ("ATC_RAT_PIT_D", 0.002, 0.0, 0.05),
    ("ATC_RAT_YAW_P", 0.5, 0.1, 2.5),
    ("ATC_RAT_YAW_I", 0.05, 0.01, 1.0),
    ("ANGLE_MAX", 3000.0, 1000.0, 8000.0),
    ("WPNAV_SPEED", 200.0, 20.0, 2000.0),
    ("WPNAV_SPEED_UP", 100.0, 10.0, 1000.0),
    ("WPNAV_SPEED_DN", 75.0, 10.0, 500.0),
    ("LAND_SPEED", 50.0, 30.0, 200.0),
    ("FS_EKF_ACTION", 1.0, 0.0, 3.0),
    ("SIM_RATE_HZ", 1200.0, 100.0, 4000.0),
];

#[derive(Debug, Clone)]
pub struct Params {
    values: Vec<f32>,
}

/// The answer to a PARAM_SET.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum SetResult {
    Accepted {
        index: usize,
        value: f32,
    },
    /// Out of range: nothing changed; the current value goes back.
    Refused {
        index: usize,
        current: f32,
    },
    Unknown,
}

impl Default for Params {
    fn default() -> Self {
        Params {
            values: TABLE.iter().map(|t| t.1).collect(),
        }
    }
}

impl Params {
    pub fn count(&self) -> usize {
        TABLE.len()
    }

    pub fn index(&self, name: &str) -> Option<usize> {
        TABLE.iter().position(|t| t.0 == name)
    }

    pub fn name(&self, i: usize) -> &'static str {
        TABLE[i].0
    }

    pub fn value(&self, i: usize) -> f32 {
        self.values[i]
    }

    /// A value by name; the name must be in the table (a typo in our code is a bug).
    pub fn get(&self, name: &str) -> f32 {
        self.values[self
            .index(name)
            .unwrap_or_else(|| panic!("stand-in parameter {name} not in its table"))]
    }

    pub fn set(&mut self, name: &str, value: f32) -> SetResult {
        let Some(index) = self.index(name) else {
            return SetResult::Unknown;
        };
        let (_, _, lo, hi) = TABLE[index];
        if !value.is_finite() || value < lo || value > hi {
            return SetResult::Refused {
                index,
                current: self.values[index],
            };
        }
        self.values[index] = value;
        SetResult::Accepted { index, value }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn out_of_range_is_refused_and_unknown_is_unknown() {
        let mut p = Params::default();
        assert_eq!(p.get("VISO_DELAY_MS"), 10.0);
        assert!(matches!(
            p.set("VISO_DELAY_MS", 50.0),
            SetResult::Accepted { value: 50.0, .. }
        ));
        assert!(matches!(
            p.set("VISO_DELAY_MS", 400.0),
            SetResult::Refused { current: 50.0, .. }
        ));
        assert_eq!(p.set("NO_SUCH_PARAM", 1.0), SetResult::Unknown);
        for i in 0..p.count() {
            assert_eq!(p.index(p.name(i)), Some(i));
            assert!(p.name(i).len() <= 16);
        }
    }
}
