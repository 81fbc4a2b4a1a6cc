# 3-PRS PM I (the paper's Table 2) on the X/Y axes of a five-axis machine, with tool-centre-point
# compensation: tool-tip goals on tool_goal, five joints (X, Y, three sliders) in one ruckig trajectory.
# SI units throughout: metres, radians, seconds. Load with
#   ros2 run prs3_ros prs3_node --ros-args --params-file config/pm1_xy.yaml
# The node waits for joint_states (start_from: joint_states) before it commands anything.
/**/prs3_kinematics:            # any namespace: /head1/prs3_kinematics gets these values too
  ros__parameters:
    mechanism:
      preset: pm1
      leg_length_m: 0.2        # the paper gives none; 0.2 m reaches about +-30 deg at home height
      mode: above              # spherical joint above the slider
      pm1:
        R_m: 0.125
        r_m: 0.080
    limits:
      stroke_m: [0.105, 0.195]
      tilt_max_rad: [0.5235987755982988, 0.5235987755982988]   # +-30 deg
      cone_max_rad: 0.0        # 0 = no spherical-joint cone check
      max_velocity_m_s: [0.1, 0.1, 0.1]
      max_acceleration_m_s2: [1.0, 1.0, 1.0]
      max_jerk_m_s3: [20.0, 20.0, 20.0]
      xy_max_velocity_m_s: [0.2, 0.2]
      xy_max_acceleration_m_s2: [2.0, 2.0]
      xy_max_jerk_m_s3: [40.0, 40.0]
      tool_max_velocity: [0.05, 0.05, 0.05, 0.5, 0.5]        # x, y, z [m/s]; psi, theta [rad/s]
      tool_max_acceleration: [0.5, 0.5, 0.5, 5.0, 5.0]
      tool_max_jerk: [10.0, 10.0, 10.0, 100.0, 100.0]
    machine:
      tool_length_m: 0.12          # tool tip 120 mm below the platform centre, on the spindle axis
      tool_offset_xy_m: [0.0, 0.0]
      base_offset_m: [0.0, 0.0, 0.0]
      xy_travel_m: [-0.3, 0.3, -0.3, 0.3]
    control_rate_hz: 500.0
    axes: head_xy
    interpolation: tool          # tool: the tip moves on straight lines; joint: ruckig in joint space
    machine_frame: prs3_machine
    joint_names: [axis_x, axis_y, slider_1, slider_2, slider_3]
    base_frame: prs3_base
    command_out_type: none     # none | Float64MultiArray | JointTrajectory
