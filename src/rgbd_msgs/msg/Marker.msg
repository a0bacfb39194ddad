# One labelled skin marker seen by the camera.
#
# Pixel coordinates are in the color image, OpenCV convention (integer
# coordinates at pixel centres, origin at the top-left pixel centre),
# u to the right, v down. 3D positions are in the color camera's optical frame
# of the enclosing MarkerArray's header (x right, y down, z forward), metres.
# Unknown values are NaN, never a sentinel number.

# How the marker's position in this frame was obtained.
uint8 STATUS_LOST = 0             # not found and not predictable: position fields are NaN
uint8 STATUS_DETECTED = 1         # snapped to a detected blob in this frame
uint8 STATUS_PREDICTED = 2        # no blob: optical flow / Kalman prediction of the pixel; position NaN
uint8 STATUS_MODEL_CORRECTED = 3  # placed by the 3D articulated tracking model

# Marker label from the marker set, e.g. "xiph", "clavac", "styl_r".
string name

# Position in the color image (pixels, sub-pixel precision).
float64 u
float64 v

# Position in the camera optical frame (metres); NaN when depth is unknown.
geometry_msgs/Point position

# One of the STATUS_* constants above.
uint8 status

# Confidence in [0, 1] of the label and pixel: the share of markers of this status whose
# pixel is within 10 px of the true one, as measured on synthetic sessions (1: certain);
# NaN if not estimated.
float32 confidence
