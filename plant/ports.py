"""Port names and sizes shared by the sim station, the hardware station and the controller.

Both stations export the hand ports with these names and sizes, so the controller half of a
diagram connects to either without knowing which it drives (``manipulation``'s convention:
``<model>.<port>``).

========================  ====  ==========================================================
name                      size  meaning
========================  ====  ==========================================================
``HAND_POSITION_COMMAND``  16   (input) joint targets joint_0..joint_15, rad
``HAND_STATE``             32   measured q then v, joint order, rad and rad/s
``HAND_TACTILE``           3N   taxel k at [3k:3k+3] = (shear t1, shear t2, normal), N
``HAND_POSITION_COMMANDED`` 16  the command actually applied (sim) or latched for sending
``HARDWARE_FAULT``          4   (hardware only) the watchdog's fault word, see plant.watchdog
========================  ====  ==========================================================
"""

from plant.allegro_figures import NUM_JOINTS

HAND_POSITION_COMMAND = "hand.position_command"
HAND_STATE = "hand.state"
HAND_TACTILE = "hand.tactile"
HAND_POSITION_COMMANDED = "hand.position_commanded"
HAND_UNSENSED_FORCE = "hand.unsensed_force"
HAND_UNSENSED_EXTERNAL_FORCE = "hand.unsensed_external_force"
OBJECT_STATE = "object.state"
OBJECT_PENETRATION = "object.penetration"
HARDWARE_FAULT = "hardware.fault"
HARDWARE_DRIVER_COMMANDED = "hardware.driver_commanded"

STATE_SIZE = 2 * NUM_JOINTS


def port_sizes(num_taxels: int) -> dict:
    """{port name: size} of the hand ports every station exports, for a skin of ``num_taxels``."""
    return {HAND_STATE: STATE_SIZE, HAND_TACTILE: 3 * num_taxels, HAND_POSITION_COMMAND: NUM_JOINTS}
