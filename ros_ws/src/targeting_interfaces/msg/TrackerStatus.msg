# Published by /tracker_sim every frame, whether or not any pose was fitted.

std_msgs/Header header  # stamp: measurement time; frame_id: "localizer"
uint64 frame_number     # tracker frame counter, increments every frame
DrfStatus base_drf      # the DRF on the robot base (pose topic /tracker/base_drf/pose)
DrfStatus tool          # the DRF on the tool (pose topic /tracker/tool/pose)
DrfStatus patient_drf   # the DRF on the head clamp (pose topic /tracker/patient_drf/pose); NOT_VISIBLE with
                        # markers_total 0 when the scene has none
DrfStatus pointer       # the hand-held pointer (pose topic /tracker/pointer/pose); NOT_VISIBLE with
                        # markers_total 0 when the scene has none, NOT_VISIBLE while the hand puts it away
float64 frame_rate_hz   # frames per second the tracker runs at [Hz]
float64 noise_correlation_time_s   # correlation time of the marker noise's drift component [s]; 0: white
float64 noise_correlated_fraction  # share of the marker noise variance that drifts (0..1); averaging a short
                                   # window does not remove it
