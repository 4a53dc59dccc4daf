# The default scene with point contact (one contact point per geometry pair; the skin sees
# Gaussian blobs instead of pressure patches). Point contact needs the 2 ms step: at 5 ms
# light objects sink into the desk and slip.
station:
  contact_model: point
  time_step: 0.002
