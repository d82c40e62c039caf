# A railgym scenario file (schema: docs/scenarios.md). Load it with
#   railgym.scenarios.get_scenario("path/to/example_line.yaml")  or  gym.make(..., scenario="path/to/example_line.yaml")
name: example_line
description: start at 5 m/s on dry rail, then a wet stretch and a leaf-covered patch
duration: 30              # s, episode length
initial_speed: 5          # m/s
vehicle_mode: dynamic     # the train accelerates (omit to keep the preset's mode)
wheel_load_factor: 1.0    # x the preset's wheel load
sensor_noise_scale: 1.0   # x the preset's current-sensor noise
demand:                   # [time s, fraction of the torque limit], linear in between, held after the last
  - [0, 0.6]
  - [3, 1.0]
  - [25, 1.0]
  - [28, 0.5]
rail:
  axis: position          # segment starts in metres travelled
  transition: 5           # m of linear blend at each change
  segments:
    - {start: 0, condition: dry}
    - {start: 120, condition: wet}
    - start: 200            # leaves: an explicit Polach condition
      condition: {mu_0: 0.04, k_a: 1.0, k_s: 0.4, d: 0.15, b: 0.4}
    - {start: 260, condition: dry}
