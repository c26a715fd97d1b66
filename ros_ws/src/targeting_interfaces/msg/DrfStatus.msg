# Visibility of one dynamic reference frame (DRF) in one tracker frame.

uint8 OK = 0                 # every marker seen, pose fitted
uint8 PARTIALLY_VISIBLE = 1  # some markers lost, pose still fitted from >= 3
uint8 NOT_VISIBLE = 2        # fewer than 3 markers face the tracker: no pose published
uint8 OUT_OF_VOLUME = 3      # the DRF is outside the measurement volume: no pose published
uint8 NO_GROUND_TRUTH = 4    # the simulator has no (fresh) robot pose to measure: no pose published

string name             # DRF name: "base_drf" or "tool"
uint8 status            # one of the constants above
bool visible            # true when a pose was fitted and published for this frame
uint32 markers_seen     # markers that contributed to the fit
uint32 markers_total    # markers on the rigid body
float64 fit_rms_mm      # RMS distance between measured and fitted marker positions [mm]; NaN if not fitted
string message          # why the DRF is not (fully) visible; empty when OK
float64[36] pose_covariance  # the tracker's predicted covariance of one frame's pose error, row-major 6x6 of the
                             # twist (v [m], omega [rad]) in the DRF's own frame; zeros when not fitted
