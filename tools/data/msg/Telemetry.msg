# omniformation_msgs/msg/Telemetry: one control cycle of one robot (a run-log row of omni-agent).
# Unknown numbers are NaN; an empty array is a value the row did not have.
std_msgs/Header header          # the cycle's time; frame_id "field"
float64 t                       # fleet time since the run's start [s]
string state                    # the safety supervisor's state (running, holding, ...)
float64[] errors                # x_e, y_e [m], theta_e [rad]: the pose error in the robot's frame
float64[] command               # u, v [m/s], omega [rad/s]: the body velocity commanded
float64[] reference_velocity    # u_r [m/s], omega_r [rad/s]: the reference's velocity
float64[] wheel_setpoints       # the wheels' speed setpoints sent [rad/s]
float64 cycle_ms                # the control cycle's duration [ms]
float64 solve_ms                # the NMPC solve's duration [ms]
float64 dt                      # the sampling period delta_k [s]
float64 clock_error_ms          # the fleet clock's error estimate [ms]
float64 s                       # the leader's path parameter [m]
float64 confidence              # the localization's confidence (0..1)
float64 supply_v                # the drives' supply voltage [V]
