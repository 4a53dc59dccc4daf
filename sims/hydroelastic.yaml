# The default scene with hydroelastic contact (compliant objects, rigid hand, point-contact
# fallback between rigid pairs): contact patches instead of points on the skin.
station:
  contact_model: hydroelastic_with_fallback
  object_resolution_hint: 0.01
