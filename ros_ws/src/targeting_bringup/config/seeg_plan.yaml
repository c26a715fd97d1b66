# The default SEEG plan (DESIGN.md §8): 12 trajectories on the default scene's phantom head, in
# the patient DRF's frame (plans move with the patient). The head is a 90 mm sphere; entries lie
# on it, six per hemisphere (the head's left is +y of lwr_base, its nose towards the tracker),
# at 30-65 deg above the equator; targets are the usual deep SEEG targets' places on a sphere
# (hippocampus, amygdala, insula, orbitofrontal cortex, cingulate, SMA), 51-89 mm deep.
# The tip stops 10 mm before each entry. Every trajectory is reachable by the arm with >= 35 deg
# joint margin and keeps the tool's markers >= 27 deg inside the visibility cone at its best
# roll (test_seeg_plan.py checks this offline with the kinematics and the tracker model).
frame: patient_drf
standoff_mm: 10.0
head:
  center_mm: [155.5306, 52.9815, -84.2804]
  radius_mm: 90.0
trajectories:
- name: L-HIPP
  entry_mm: [239.6, 44.8, -53.2]
  target_mm: [170.8, 21.1, -103.8]
- name: R-HIPP
  entry_mm: [134.6, 140.5, -83.3]
  target_mm: [130.3, 58.0, -115.5]
- name: L-AMY
  entry_mm: [222.2, 29.4, -28.6]
  target_mm: [157.9, 18.4, -82.1]
- name: R-AMY
  entry_mm: [113.4, 128.7, -59.9]
  target_mm: [121.8, 51.3, -92.5]
- name: L-INS
  entry_mm: [231.2, 63.2, -36.6]
  target_mm: [178.4, 26.4, -79.6]
- name: R-INS
  entry_mm: [147.6, 139.5, -60.7]
  target_mm: [127.8, 72.5, -94.1]
- name: L-OFC
  entry_mm: [206.7, 53.3, -10.3]
  target_mm: [144.2, 21.1, -59.2]
- name: R-OFC
  entry_mm: [131.4, 122.1, -31.9]
  target_mm: [118.1, 44.8, -66.7]
- name: L-CING
  entry_mm: [227.7, 90.2, -45.5]
  target_mm: [176.0, 66.6, -73.9]
- name: R-CING
  entry_mm: [176.1, 137.3, -60.4]
  target_mm: [164.5, 77.1, -77.2]
- name: L-SMA
  entry_mm: [236.6, 82.2, -58.3]
  target_mm: [193.5, 76.4, -84.5]
- name: R-SMA
  entry_mm: [172.0, 141.2, -76.9]
  target_mm: [176.2, 92.2, -89.5]

