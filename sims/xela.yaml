# The default scene with the 368-taxel XELA layout instead of the paper's 384.
station:
  skin_layout: xela-368
