"""The tactile Allegro station: hand model, skin layout, TactileSkin, objects, stations.

Depends on drake and numpy only.
"""
