# /registration/result (transient local): the image-to-patient registration in force, from /registration.
# Points and distances are in millimetres (as Slicer stores them); the pose is in metres like every pose.

std_msgs/Header header                # stamp: when computed; frame_id: "patient_drf"
string child_frame_id                 # "image"
geometry_msgs/Pose patient_t_image    # pose of the image space in the patient DRF [m]
float64 fre_mm                        # fiducial registration error: RMS residual over the fiducials [mm]
string[] fiducial_names               # the fiducials used, in the order of the arrays below
float64[] residuals_mm                # per fiducial: |patient_T_image * image point - touched point| [mm]
float64[] image_fiducials_mm          # the fiducials' image places, x y z per fiducial (3n values) [mm]
float64[] patient_fiducials_mm        # the touched places in patient_drf, x y z per fiducial (3n values) [mm]
float64 fle_mm                        # RMS 3-D fiducial localisation error the TRE prediction assumes [mm]:
                                      # imaging and touching combined
float64 fle_from_fre_mm               # the FLE the FRE implies, sqrt(N / (N - 2)) * FRE [mm]
string outlier                        # the fiducial called an outlier; empty when the set is clean
string message                        # what the outlier test found, or why the set is clean
float64[3] pointer_t_tip_mm           # the pointer's tip used for the touches, in the pointer frame [mm]
