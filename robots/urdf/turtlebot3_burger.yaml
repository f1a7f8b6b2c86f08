# Body speed and acceleration limits of turtlebot3_burger.urdf (URDF has no
# element for them). Values as ROBOTIS publishes them for the Burger
# (max linear 0.22 m/s, max angular 2.84 rad/s; the navigation stack's
# angular acceleration limit). Wheel speed and torque limits live in the URDF
# (<limit velocity/effort> of the wheel joints); a command is also scaled down
# so that neither wheel exceeds its joint limit.
v_max_mps: 0.22
w_max_radps: 2.84
# The navigation stack allows 2.5 m/s^2; in PyBullet that makes the wheels
# slip while accelerating (about 8 mrad of heading per start), 1.0 does not.
a_max_mps2: 1.0
alpha_max_radps2: 3.2
