//! Checks on a user's embryo configuration: laying TOML over the defaults with every key and
//! type checked, number ranges ([`EMBRYO_KEYS`]), and the cross-key rules that keep the scene
//! drawable (the embryo fits in the view, the pipettes fit the embryo, the law's angle stays in
//! the range a membrane can show).

use super::config::{EmbryoConfig, DRAW_CLAMP_SD, EMBRYO_KEYS};
use super::shape::{
    circle_alpha_deg, depth_um, embryo_law, ALPHA_MAX_DEG, ALPHA_MIN_DEG, MAX_DISPLACEMENT_UM,
};
use crate::config::{check_ranges, ConfigError};

impl EmbryoConfig {
    /// Checks every range and every cross-key rule; errors name the key and its value.
    pub fn validate(&self) -> Result<(), ConfigError> {
        self.validate_ranges()?;
        let invalid = |key: &str, value: f64, reason: String| ConfigError::Invalid {
            key: key.to_string(),
            value: value.to_string(),
            reason,
        };
        let p = &self.pipettes;
        if p.holding_inner_diameter_um >= p.holding_outer_diameter_um {
            return Err(invalid(
                "pipettes.holding_inner_diameter_um",
                p.holding_inner_diameter_um,
                format!(
                    "must be below holding_outer_diameter_um = {}",
                    p.holding_outer_diameter_um
                ),
            ));
        }
        if p.injection_inner_diameter_um >= p.injection_outer_diameter_um {
            return Err(invalid(
                "pipettes.injection_inner_diameter_um",
                p.injection_inner_diameter_um,
                format!(
                    "must be below injection_outer_diameter_um = {}",
                    p.injection_outer_diameter_um
                ),
            ));
        }
        let upp = self.camera.um_per_px;
        let e = &self.embryo;
        let r_min_px = e.radius_um * (1.0 - DRAW_CLAMP_SD * e.radius_sd_fraction) / upp;
        let r_max_px = e.radius_um * (1.0 + DRAW_CLAMP_SD * e.radius_sd_fraction) / upp;
        if r_min_px < MIN_RADIUS_PX {
            return Err(invalid(
                "embryo.radius_um",
                e.radius_um,
                format!("the smallest embryo drawn must span {MIN_RADIUS_PX} px at camera.um_per_px = {upp}"),
            ));
        }
        let half_width_px = p.injection_outer_diameter_um / 2.0 / upp;
        if half_width_px < MIN_INJECTION_HALF_WIDTH_PX {
            return Err(invalid(
                "pipettes.injection_outer_diameter_um",
                p.injection_outer_diameter_um,
                format!(
                    "must span {} px at camera.um_per_px = {upp}",
                    2.0 * MIN_INJECTION_HALF_WIDTH_PX
                ),
            ));
        }
        if p.axis_offset_px.abs() + half_width_px > MAX_CONTACT_FRACTION * r_min_px {
            return Err(invalid(
                "pipettes.axis_offset_px",
                p.axis_offset_px,
                format!(
                    "|offset| + half the injection pipette must stay within {MAX_CONTACT_FRACTION} of the \
                     smallest radius drawn ({r_min_px:.1} px)"
                ),
            ));
        }
        if p.holding_inner_diameter_um / 2.0 / upp > MAX_CONTACT_FRACTION * r_min_px {
            return Err(invalid(
                "pipettes.holding_inner_diameter_um",
                p.holding_inner_diameter_um,
                format!("the lumen must be narrower than the embryo ({r_min_px:.1} px radius)"),
            ));
        }
        let (w, h) = (f64::from(self.camera.width_px), f64::from(self.camera.height_px));
        let [cx, cy] = e.centre_px;
        let margin = r_max_px + VIEW_MARGIN_PX;
        if cx - margin < 0.0 || cx + margin > w - 1.0 || cy - margin < 0.0 || cy + margin > h - 1.0 {
            return Err(ConfigError::Invalid {
                key: "embryo.centre_px".into(),
                value: format!("[{cx}, {cy}]"),
                reason: format!(
                    "the embryo (up to {r_max_px:.1} px radius) and {VIEW_MARGIN_PX} px around it must lie \
                     inside the {w}x{h} view"
                ),
            });
        }
        let depth_at_max = depth_um(e, e.radius_um, MAX_DISPLACEMENT_UM) / e.radius_um;
        if depth_at_max > MAX_DEPTH_FRACTION {
            return Err(invalid(
                "embryo.dimple_depth_limit_fraction",
                e.dimple_depth_limit_fraction,
                format!(
                    "the dimple would reach {depth_at_max:.2} r at d = {MAX_DISPLACEMENT_UM} µm; at most \
                     {MAX_DEPTH_FRACTION} r (raise dimple_half_depth_displacement_um or lower this)"
                ),
            ));
        }
        self.validate_law()
    }

    fn validate_ranges(&self) -> Result<(), ConfigError> {
        check_ranges(&self.to_table(), EMBRYO_KEYS)
    }

    /// The law must give a drawable angle over the whole displacement range for every
    /// embryo that can be drawn (radius and stiffness at their clamped extremes).
    fn validate_law(&self) -> Result<(), ConfigError> {
        let l = &self.law;
        let (e, upp) = (&self.embryo, self.camera.um_per_px);
        let half_width_px = self.pipettes.injection_outer_diameter_um / 2.0 / upp;
        let v_axis = -self.pipettes.axis_offset_px;
        let mean_circle = circle_alpha_deg(e.radius_um / upp, v_axis, half_width_px);
        let steps = (MAX_DISPLACEMENT_UM / LAW_CHECK_STEP_UM) as usize;
        for radius_sd in [-DRAW_CLAMP_SD, DRAW_CLAMP_SD] {
            let radius_px = e.radius_um * (1.0 + radius_sd * e.radius_sd_fraction) / upp;
            let ratio = circle_alpha_deg(radius_px, v_axis, half_width_px) / mean_circle;
            for stiffness_sd in [-DRAW_CLAMP_SD, DRAW_CLAMP_SD] {
                let stiffness = 1.0 + stiffness_sd * l.stiffness_sd_fraction;
                let law = embryo_law(&l.mean_law(), ratio, stiffness);
                for i in 0..=steps {
                    let d = i as f64 * LAW_CHECK_STEP_UM;
                    let alpha = law.alpha_deg(d);
                    if !(ALPHA_MIN_DEG..=ALPHA_MAX_DEG).contains(&alpha) {
                        return Err(ConfigError::Invalid {
                            key: "law".into(),
                            value: format!(
                                "c0 = {}, c1 = {}, c2 = {}, stiffness_sd_fraction = {}",
                                l.c0, l.c1, l.c2, l.stiffness_sd_fraction
                            ),
                            reason: format!(
                                "α = {alpha:.1}° at d = {d} µm (stiffness factor {stiffness:.3}); a \
                                 membrane can show {ALPHA_MIN_DEG}° to {ALPHA_MAX_DEG}° for d in \
                                 0..={MAX_DISPLACEMENT_UM} µm"
                            ),
                        });
                    }
                }
            }
        }
        Ok(())
    }
}

/// Smallest embryo radius drawn, px: below it the rim and the dimple are not resolved.
const MIN_RADIUS_PX: f64 = 20.0;
/// Smallest half-width of the injection pipette, px.
const MIN_INJECTION_HALF_WIDTH_PX: f64 = 1.5;
/// Pipette contact (axis offset plus half-width, or the holding lumen) within this fraction of r.
const MAX_CONTACT_FRACTION: f64 = 0.5;
/// Free view around the embryo, px: room for the pipettes' mouths.
const VIEW_MARGIN_PX: f64 = 8.0;
/// Deepest dimple the construction supports, as a fraction of the radius.
const MAX_DEPTH_FRACTION: f64 = 0.7;
/// Displacement step of the law check.
const LAW_CHECK_STEP_UM: f64 = 10.0;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn cross_key_rules_name_the_key() {
        let cases = [
            (
                "[pipettes]\ninjection_inner_diameter_um = 120",
                "pipettes.injection_inner_diameter_um",
            ),
            ("[embryo]\ncentre_px = [60, 512]", "embryo.centre_px"),
            ("[pipettes]\naxis_offset_px = 40", "pipettes.axis_offset_px"),
            ("[law]\nc1 = 0.01", "law"),
            (
                "[embryo]\ndimple_depth_limit_fraction = 0.95\ndimple_half_depth_displacement_um = 300",
                "embryo.dimple_depth_limit_fraction",
            ),
        ];
        for (text, key) in cases {
            let e = EmbryoConfig::from_toml_str(text).unwrap_err();
            assert!(e.to_string().starts_with(key), "{text}: {e}");
        }
    }
}
