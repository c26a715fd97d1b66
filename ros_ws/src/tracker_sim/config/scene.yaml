# Ground truth of the simulated cell: where the tracker, the robot, the DRFs, the planning
# images and the pointer really are. Calibration must recover drf_T_base (Y) and tcp_T_tool (X)
# from measurements, registration patient_T_image, pivot calibration the pointer's tip; only
# tracker_sim and evaluation code (tests, analysis) read this file.
#
# Poses: position [x, y, z] in metres, orientation quaternion [x, y, z, w]; `a_T_b` is the
# pose of frame b in frame a (docs/design.md §3 "Poses").
#
# How the default was laid out (lwr_base: z up, x towards the tracker):
# * the tracker (localizer, z = viewing axis away from the camera) stands at
#   (2.40, 0.35, 1.05) m in lwr_base, looking at (0.45, 0.00, 0.30) m, camera x axis
#   horizontal; that is loc_T_base = loc_T_drf @ drf_T_base;
# * the base DRF sits on the robot base at (0.16, -0.12, 0.06) m, its marker plane facing
#   the camera (2.49 m away), twisted 110 deg about its normal;
# * the tool DRF is held 0.10 m from the flange at (-0.085, 0.030, 0.045) m in lwr_tcp and
#   faces the camera exactly at the ready pose below (1.91 m away), twisted -100 deg about
#   its normal, so the tool's markers vanish once it is tilted about 42 deg away.
# * the phantom head (a sphere of 90 mm radius) is centred at (0.60, 0.00, 0.10) m, in reach
#   under the tool; the patient DRF sits on the head clamp at (0.76, -0.06, 0.03) m, on the
#   camera's side of the head, its marker plane facing the camera (1.97 m away), twisted 35 deg
#   about its normal; the phantom is given in its frame (where plans are expressed);
# * the true tool carries the default tool's guide (targeting_core/config/default_tool.yaml,
#   machined: no error), its tip 0.16 m beyond the flange on the flange axis.
# * the planning images (frames.patient_T_image, what registration must recover): image axes
#   L, P, S along the head's anatomy (left = +y of lwr_base, anterior = towards the tracker =
#   +x, so P = -x; superior = up = +z), then tilted 8 deg about the generic axis
#   (0.601, -0.300, 0.741) of lwr_base (a patient never lies square in the scanner); the image
#   origin is placed so the head centre sits at (1.5, 21.0, 38.0) mm in image, i.e. the origin
#   at (0.6177, 0.0021, 0.0604) m in lwr_base;
# * eight fiducials on the head (phantom.fiducials, in image): on the 90 mm sphere (within
#   0.01 mm), 15-75 deg above its equator, spread round the head with the camera's side favoured;
# * the pointer: four markers on a plate at the back of its handle, the plate's normal 55 deg
#   from the handle's axis so its markers face the camera while the tip touches any fiducial or
#   pivots in the divot; the divot sits on the head clamp 62 mm from the patient DRF's origin,
#   behind its marker plane, 141 mm from the head centre (about (0.70, -0.075, 0.035) m in lwr_base).
# X rotates by 123.7 deg and Y by 86.2 deg: generic, far from the identity and from 180 deg.

frames:
  loc_T_drf:
    position: [-0.066879967, 0.115890859, 2.490119752]
    orientation: [0.178988220366, 0.983485097621, -0.020467425447, 0.017359845165]
  drf_T_base:
    position: [-0.140315859, 0.053929088, -0.144924509]
    orientation: [0.359693161891, -0.414875368388, 0.406142414205, 0.730443425172]
  tcp_T_tool:
    position: [-0.085, 0.03, 0.045]
    orientation: [-0.579832009976, -0.577042810694, 0.328765032882, 0.471942780417]
  loc_T_patient:
    position: [-0.113822132, 0.356786585, 1.938516922]
    orientation: [0.944846904472, -0.313348089931, 0.056056669203, 0.077038636301]
  patient_T_image:
    position: [0.129012504, 0.018985093, -0.089593158]
    orientation: [-0.45198571978, 0.082460251702, -0.313161941078, 0.831167140029]

# The phantom head in the patient DRF's frame: a sphere (plans put entries on it).
phantom:
  center_mm: [155.531, 52.982, -84.28]
  radius_mm: 90.0
  fiducials:                    # true positions in image [mm] (LPS)
    F1: [-6.24, -63.27, 68.65]
    F2: [-71.08, -8.92, 82.01]
    F3: [69.32, -23.73, 76.72]
    F4: [-52.79, 54.03, 101.73]
    F5: [66.07, 41.48, 97.25]
    F6: [-24.93, -22.79, 112.05]
    F7: [26.02, -20.01, 114.27]
    F8: [7.87, 51.17, 122.55]

# The robot pose the scene was designed around (lwr_sim's nominal FK at its "ready" joints, flange
# z axis straight down); used by consistency checks only, never to drive the robot.
reference:
  ready_base_T_tcp:
    position: [0.5500016, 0.0, 0.4507235]
    orientation: [0.0, 1.0, 0.0, 0.0]

# Rigid bodies: four active markers each (as in the paper), planar, in a non-symmetric
# layout: all six pairwise distances differ by >= 2.7 mm; the DRFs' lie within 49-97 mm, the
# pointer's (a 153 x 77 mm plate at the back of its handle) 40-158 mm, >= 4.5 mm apart and from
# every other body's, so no body can be mistaken for another. The pointer's plate is as wide as
# that allows: its tip, 165 mm away, moves 0.30-0.32 mm RMS per frame under the marker noise (a
# 33 mm-wide plate: 0.53 mm); no marker sits near its centroid (one there would carry most of
# the fit residual and trip the outlier test).
# markers_mm: positions in the DRF's own frame [mm]; normal: the markers' emission axis.
rigid_bodies:
  base_drf:
    markers_mm:
      - [49.0, 14.0, 0.0]
      - [7.0, -49.0, 0.0]
      - [-44.0, -5.0, 0.0]
      - [-10.0, 39.0, 0.0]
    normal: [0.0, 0.0, 1.0]
  tool:
    markers_mm:
      - [-40.0, -24.0, 0.0]
      - [-23.0, 40.0, 0.0]
      - [35.0, 24.0, 0.0]
      - [28.0, -39.0, 0.0]
    normal: [0.0, 0.0, 1.0]
  patient_drf:
    markers_mm:
      - [-45.0, -20.0, 0.0]
      - [-10.0, 42.0, 0.0]
      - [38.0, 30.0, 0.0]
      - [30.0, -36.0, 0.0]
    normal: [0.0, 0.0, 1.0]
  pointer:                      # frame: origin within 1 mm of the markers' centroid, z = the plate's normal
    markers_mm:
      - [-71.0, -11.0, 0.0]
      - [56.0, -47.0, 0.0]
      - [-68.0, 29.0, 0.0]
      - [82.0, 30.0, 0.0]
    normal: [0.0, 0.0, 1.0]

# The hand-held pointer (stylus; tracker_sim.hand): its true tip, the divot it is pivoted in,
# and the simulated hand's defaults (the node's hand_* parameters default to these).
pointer:
  tip_mm: [-135.0, 1.5, -95.0]  # in pointer: 165 mm from the origin, 55 deg behind the plate
  divot_mm: [20.8, 29.7, -50.4] # in patient_drf, on the head clamp
  tremor_mm: 0.2                # RMS magnitude of the 3-D tremor of the tip while touching
  tremor_band_hz: [2.0, 6.0]    # the tremor's band
  pivot_cone_deg: 25.0          # half-angle of the cone the handle sweeps about the divot
  pivot_period_s: 4.0           # one turn round the cone

# The tracker's measurement model (NDI Optotrak Certus-like). The node's parameters of the
# same names default to these values.
tracker:
  noise_lateral_mm: 0.1         # per-axis RMS marker noise across the view (localizer x, y)
  noise_depth_mm: 0.15          # RMS marker noise along the viewing axis (localizer z)
  noise_correlation_time_s: 0.0 # correlation time of the drifting share of that noise; 0: white
  noise_correlated_fraction: 0.0  # share of the noise variance that drifts (AR(1) per marker coordinate)
  resolution_mm: 0.01           # marker coordinates are quantised to this step
  visibility_cone_deg: 42.0     # a marker is lost beyond this angle from the line of sight
  max_marker_residual_mm: 0.5   # markers fitting worse are rejected as outliers (no false
                                # rejection in 40000 noise-only DRF frames: max 0.43 mm)
  volume:                       # frustum along the localizer z axis
    near_m: 1.5
    far_m: 6.0
    half_angle_horizontal_deg: 25.0
    half_angle_vertical_deg: 20.0
