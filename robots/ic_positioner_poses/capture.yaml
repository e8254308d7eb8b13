# Two-axis positioner seen by a fixed camera: 205 real target poses from
# ros-industrial/industrial_calibration (Apache-2.0), written by
# robots/make_ic_positioner_poses.py. Noise: 0.2 mm and 2 mrad per component.
observations: poses
tool_frame: target_mount
mount: eye-to-hand
position_std: 0.0002
orientation_std: 0.002
initial_guess:
  camera_T_base:
  - - 1.0
    - 0.0
    - 0.0
    - -2.2
  - - 0.0
    - 1.0
    - 0.0
    - -0.7
  - - 0.0
    - 0.0
    - 1.0
    - -1.075
  - - 0.0
    - 0.0
    - 0.0
    - 1.0
  tool_T_board:
  - - 0.0
    - 0.0
    - -0.9999999999999998
    - 0.17
  - - -0.9800663406535325
    - 0.19867050087517696
    - 0.0
    - -0.65
  - - 0.19867050087517696
    - 0.9800663406535325
    - 0.0
    - 0.5
  - - 0.0
    - 0.0
    - 0.0
    - 1.0
