# LDS-01 "worst in-spec unit" profile: the same geometry, noise, dropouts,
# mixed pixels and intensity as lds01.yaml, but a systematic bias that uses
# most of the datasheet's accuracy band (+/-5 % beyond 0.5 m) instead of about
# half of it.  Nominal unit (rho 0.5, normal incidence): +12 mm at 0.5 m,
# +33 mm at 1 m (66 %), +79 mm at 2 m (79 %), +122 mm at 3 m (81 %); the worst
# unit the distribution can draw, on the worst surface that still returns,
# reaches 94 % of the band (at 2.7 m) and never leaves it (300 draws through
# sim.noise.envelope, as tests/sim/test_noise.py does for lds01).  Shape: a
# zero-point offset of -12 mm and a +4.8 % scale error (a mis-calibrated
# baseline / focal length), slightly saturating with range; the near band
# [0.12, 0.5) m keeps its 15 mm limit, which is why the scale cannot be larger.
# Used to ask whether the ANN's effect on SLAM shows once the bias is a
# sizeable share of a 5 cm cell (docs/ann.md, EXPERIMENTS.md).
#
# Base: ROBOTIS LDS-01 (HLS-LFCD2) sensor profile.
#
# The formulas these parameters feed are in the docstring of sim/noise.py.
# Symbols: d = true range (m), rho = surface reflectivity in [0, 1],
# theta = incidence angle (rad, 0 = beam along the surface normal),
# s = sin(theta)^2.  A parameter given as {mean, std} is drawn once per sensor
# unit from a normal distribution clipped to mean +/- clip_sigma * std
# (SensorUnit.draw); a plain number is the same for every unit.
#
# Datasheet (LDS-01): 360 deg, 1 deg resolution, 0.12-3.5 m, 5 Hz (0.2 s/turn),
# accuracy +/-15 mm (0.12-0.5 m) and +/-5 % (0.5-3.5 m),
# precision +/-10 mm (0.12-0.5 m) and +/-3.5 % (0.5-3.5 m).
# Reading: accuracy bounds the systematic bias |b|; precision is 2 sigma of the
# random part.  The defaults below keep every unit the distribution can draw
# inside both bands for every surface that returns a reading (checked by
# tests/sim/test_noise.py and plotted by `cslam plot-noise`).

name: lds01_worst

# --- geometry (as the hls_lfcd_lds_driver publishes LaserScan) --------------
n_beams: 360                # beams per turn
angle_min_deg: 0.0          # beam 0 along the laser x axis
angle_increment_deg: 1.0    # CCW
min_range_m: 0.12           # readings below this are reported as 0.0
max_range_m: 3.5            # readings above this are reported as 0.0
turn_period_s: 0.2          # one turn (5 Hz); beams are spread over it
quantum_m: 0.001            # the driver reports whole millimetres

# --- datasheet bands (used for checks and plots, not by the model) ----------
datasheet:
  band_split_m: 0.5         # near band [min_range, 0.5), far band [0.5, max_range]
  accuracy_near_m: 0.015    # |bias| <= 15 mm in the near band
  accuracy_far_frac: 0.05   # |bias| <= 5 % of d in the far band
  precision_near_m: 0.010   # 2 sigma <= 10 mm in the near band
  precision_far_frac: 0.035 # 2 sigma <= 3.5 % of d in the far band

# --- systematic bias b(d, rho, theta) ----------------------------------------
#   b = c0 + c1*d + (c2 + k_rho*(rho_ref - rho) + k_theta*s) * d^2
#       + a_near * exp(-(d - min_range)/near_length) + a_ripple * d * sin(2 pi d / ripple_period + phi)
bias:
  clip_sigma: 2.0                             # per-unit draws stay within mean +/- 2 std
  offset_m: {mean: -0.012, std: 0.0005}       # c0: zero-point (timing) offset
  linear: {mean: 0.048, std: 0.001}            # c1 (m/m): baseline / focal-length calibration error
  quadratic_per_m: {mean: -0.0015, std: 0.0002} # c2 (1/m): triangulation pixel-centroid offset, error ~ d^2
  near_amp_m: {mean: 0.005, std: 0.001}       # a_near: close-range defocus bump
  near_length_m: 0.08                         # decay length of the close-range bump
  ripple_amp: {mean: 0.0015, std: 0.0004}    # a_ripple (m/m): lens-distortion ripple, grows with d
  ripple_period_m: 1.4                        # ripple period in range; phase phi uniform per unit
  reflectivity_ref: 0.5                       # rho at which the reflectivity term vanishes
  reflectivity_quad_per_m: {mean: 0.001, std: 0.0002}  # k_rho (1/m): dark surfaces read long, bright short
  incidence_quad_per_m: {mean: 0.001, std: 0.0002}    # k_theta (1/m): oblique spots smear, read long

# --- random part: zero-mean Gaussian with std sigma(d, rho, theta) -----------
#   sigma = u_sigma * (sigma0 + k_sigma*d^2) * (1 + g_rho*(1 - rho)^2) * (1 + g_theta*s)
noise:
  clip_sigma: 2.0
  std_floor_m: 0.0015                  # sigma0
  std_quad_per_m: 0.0024               # k_sigma (1/m): triangulation precision falls as d^2
  dark_gain: 0.45                      # g_rho: weak returns are noisier
  incidence_gain: 0.35                 # g_theta: oblique returns are noisier
  unit_scale: {mean: 1.0, std: 0.08}   # u_sigma: per-unit noise level

# --- dropouts (reported as 0.0) -----------------------------------------------
#   signal S = rho * cos(theta) * (1 m / d)^2
#   P(return) = (1 - random_prob) * L((ln S - ln min_signal)/signal_softness)
#               * L((grazing_deg - theta_deg)/grazing_softness_deg),  L = logistic
# plus: true or measured range outside [min_range_m, max_range_m] -> 0.0.
dropout:
  random_prob: 0.003          # spurious misses (dust, timing)
  min_signal: 0.025           # S at which half the returns vanish: rho 0.1 fades at ~2 m, rho 0.3 at ~3.5 m
  signal_softness: 0.15       # width of the fade in ln S
  grazing_deg: 80.0           # incidence at which half the returns vanish
  grazing_softness_deg: 2.0

# --- mixed pixels at depth edges ----------------------------------------------
# A beam whose neighbour (previous or next beam) is a return at least min_jump_m
# nearer or farther straddles the edge with probability prob and reads
# d + w * (d_neighbour - d), w ~ U(0, 1), before bias and noise.
mixed_pixel:
  min_jump_m: 0.10
  prob: 0.3

# --- intensity channel ----------------------------------------------------------
#   I = min(max_value, gain_u * rho * cos(theta) * (1 m / max(d, saturation_range_m))^2)
#       * (1 + noise_frac * n),  n ~ N(0, 1); rounded to whole counts; 0 for dropouts.
intensity:
  gain: {mean: 2000.0, std: 100.0}   # gain_u: counts for rho = 1 at 1 m, normal incidence
  saturation_range_m: 0.25           # the receiver saturates nearer than this
  max_value: 30000.0                 # receiver saturation (counts)
  noise_frac: 0.05
