"""Test-wide settings: Drake may use Meshcat and LCM but never download packages."""
import os

os.environ.setdefault("DRAKE_ALLOW_NETWORK", "meshcat:lcm")
