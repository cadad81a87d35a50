//! Built-in index maps (FORMATS.md §10 decisions) for the recipe's LeRobot-format and RLDS
//! sources, as TOML under `ingest/presets/`. A `sources.toml` names one by id or declares its own.

use wamdata_manifests::index_map::{IndexMap, IndexMapConfig, IndexMapError};

/// `(id, TOML)` of every built-in index map.
pub const PRESETS: &[(&str, &str)] = &[
    (
        "robocoin.eef_sim_pose.v1",
        include_str!("../presets/robocoin_eef_sim_pose.toml"),
    ),
    (
        "interndata.bimanual.tcp_to_robot.v1",
        include_str!("../presets/interndata_bimanual.toml"),
    ),
    (
        "interndata.franka.tcp_to_robot.v1",
        include_str!("../presets/interndata_franka.toml"),
    ),
    (
        "droid.lerobot.v1",
        include_str!("../presets/droid_lerobot.toml"),
    ),
    ("droid.rlds.v1", include_str!("../presets/droid_rlds.toml")),
];

/// The built-in index map `id`, validated; `None` if there is no such preset.
pub fn preset(id: &str) -> Option<Result<IndexMap, IndexMapError>> {
    PRESETS
        .iter()
        .find(|(name, _)| *name == id)
        .map(|(_, text)| IndexMapConfig::from_toml_str(text).and_then(|c| c.build()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::collections::BTreeMap;
    use wamdata_manifests::ACTION_DIM;
    use wamdata_manifests::rotation::{self, EulerConvention, QuatOrder};

    fn slots(map: &IndexMap, fields: &[(&str, Vec<f64>)]) -> [f32; ACTION_DIM] {
        let native: BTreeMap<&str, Vec<f64>> =
            fields.iter().map(|(k, v)| (*k, v.clone())).collect();
        let m = map.action();
        let mut local = vec![0.0; m.local_dim()];
        m.convert(|f| native.get(f).map(Vec::as_slice), &mut local)
            .unwrap_or_else(|e| panic!("{e}"));
        let mut u = [0.0f32; ACTION_DIM];
        m.scatter(&local, &mut u);
        u
    }

    fn close(u: &[f32], start: usize, want: &[f64]) {
        for (i, w) in want.iter().enumerate() {
            assert!(
                (f64::from(u[start + i]) - w).abs() < 1e-6,
                "slot {}: {} vs {w}",
                start + i,
                u[start + i]
            );
        }
    }

    #[test]
    fn every_preset_builds_with_its_id() {
        for (id, _) in PRESETS {
            let map = preset(id).unwrap().unwrap_or_else(|e| panic!("{e}"));
            assert_eq!(map.id(), *id);
            assert!(
                map.action().mask().count() > 0 && map.state().mask() == map.action().mask(),
                "{id}: state and action fill the same slots"
            );
        }
        assert!(preset("nope").is_none());
    }

    #[test]
    fn robocoin_euler_and_flipped_grippers() {
        let map = preset("robocoin.eef_sim_pose.v1").unwrap().unwrap();
        let pose = vec![
            0.1,
            0.2,
            0.3,
            0.0,
            0.0,
            std::f64::consts::FRAC_PI_2,
            0.4,
            -0.5,
            0.6,
            0.3,
            -0.2,
            1.1,
        ];
        let u = slots(
            &map,
            &[
                ("eef_sim_pose_action", pose),
                ("gripper_open_scale_action", vec![0.25, 1.0]),
            ],
        );
        close(&u, 0, &[0.1, 0.2, 0.3]);
        close(&u, 3, &[0.0, 1.0, 0.0, -1.0, 0.0, 0.0]); // yaw 90°
        close(&u, 9, &[0.75]); // open scale 0.25 → closure 0.75
        close(&u, 34, &[0.4, -0.5, 0.6]);
        let m =
            rotation::euler_to_matrix([0.3, -0.2, 1.1], EulerConvention::EXTRINSIC_XYZ).unwrap();
        close(&u, 37, &rotation::matrix_to_rot6(&m));
        close(&u, 43, &[0.0]); // fully open → 0
        let mask = map.action().mask();
        assert_eq!(
            mask.indices().collect::<Vec<_>>(),
            (0..10).chain(34..44).collect::<Vec<_>>()
        );
    }

    #[test]
    fn interndata_quaternions_are_wxyz_and_franka_fills_the_right_block() {
        let h = std::f64::consts::FRAC_1_SQRT_2;
        let map = preset("interndata.franka.tcp_to_robot.v1")
            .unwrap()
            .unwrap();
        // wxyz (h, 0, 0, h) = 90° about z.
        let u = slots(
            &map,
            &[(
                "actions.tcp_to_robot_pose",
                vec![0.5, 0.0, 0.2, h, 0.0, 0.0, h],
            )],
        );
        close(&u, 34, &[0.5, 0.0, 0.2]);
        close(&u, 37, &[0.0, 1.0, 0.0, -1.0, 0.0, 0.0]);
        assert_eq!(
            map.action().mask().indices().collect::<Vec<_>>(),
            (34..43).collect::<Vec<_>>(),
            "gripper masked"
        );
        let bi = preset("interndata.bimanual.tcp_to_robot.v1")
            .unwrap()
            .unwrap();
        let q = [0.1, 0.7, -0.2, 0.6];
        let u = slots(
            &bi,
            &[
                (
                    "actions.left_tcp_to_robot_pose",
                    vec![0.0, 0.0, 0.0, q[0], q[1], q[2], q[3]],
                ),
                (
                    "actions.right_tcp_to_robot_pose",
                    vec![0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0],
                ),
            ],
        );
        close(
            &u,
            3,
            &rotation::matrix_to_rot6(&rotation::quat_to_matrix(q, QuatOrder::Wxyz).unwrap()),
        );
        close(&u, 37, &[1.0, 0.0, 0.0, 0.0, 1.0, 0.0]); // identity
    }

    #[test]
    fn droid_gripper_is_not_flipped() {
        for id in ["droid.lerobot.v1", "droid.rlds.v1"] {
            let map = preset(id).unwrap().unwrap();
            let (pose, grip) = if id == "droid.rlds.v1" {
                (
                    "steps/action_dict/cartesian_position",
                    "steps/action_dict/gripper_position",
                )
            } else {
                ("action.cartesian_position", "action.gripper_position")
            };
            let u = slots(
                &map,
                &[
                    (pose, vec![0.4, 0.1, 0.3, 0.0, 0.0, 0.0]),
                    (grip, vec![0.9]),
                ],
            );
            close(&u, 34, &[0.4, 0.1, 0.3]);
            close(&u, 43, &[0.9]);
            assert_eq!(
                map.action().mask().indices().collect::<Vec<_>>(),
                (34..44).collect::<Vec<_>>()
            );
        }
    }
}
