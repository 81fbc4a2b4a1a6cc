# 3-PRS PM II (the paper's Table 4): a = 125, b = 150, c = 80, e = 60 mm, stroke [105, 195] mm.
# SI units throughout: metres, radians, seconds. Load with
#   ros2 run prs3_ros prs3_node --ros-args --params-file config/pm2.yaml
# The node waits for joint_states (start_from: joint_states) before it commands anything.
/**/prs3_kinematics:            # any namespace: /head1/prs3_kinematics gets these values too
  ros__parameters:
    mechanism:
      preset: pm2
      leg_length_m: 0.2        # the paper gives none; 0.2 m reaches about +-30 deg at home height
      mode: above              # spherical joint above the slider
      pm2:
        a_m: 0.125
        b_m: 0.150
        c_m: 0.080
        e_m: 0.060
    limits:
      stroke_m: [0.105, 0.195]
      tilt_max_rad: [0.5235987755982988, 0.5235987755982988]   # +-30 deg
      cone_max_rad: 0.0        # 0 = no spherical-joint cone check
      max_velocity_m_s: [0.1, 0.1, 0.1]
      max_acceleration_m_s2: [1.0, 1.0, 1.0]
      max_jerk_m_s3: [20.0, 20.0, 20.0]
    control_rate_hz: 500.0
    joint_names: [slider_1, slider_2, slider_3]
    base_frame: prs3_base
    command_out_type: none     # none | Float64MultiArray | JointTrajectory
