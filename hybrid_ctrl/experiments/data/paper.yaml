# The numbers of Funabashi et al., "Multi-Fingered In-Hand Manipulation with Various Object
# Properties Using Graph Convolutional Networks and Distributed Tactile Sensors" (IEEE RA-L 2022),
# as the report sets them beside ours. Trials on the real Allegro hand with uSkin; ours are
# simulated. Object names are this project's catalog names (plant/data/objects.yaml).
source: Funabashi et al., IEEE RA-L 2022 (../shared/reference/paper-gcn-inhand-manipulation.tex)

# Table I and Sec. V-A: 5 trials per model on the potato chip cylinder; success = palm to
# object under 2 cm and orientation to the palm under 15 deg at the final posture.
table_1:
  - {model: model-i, successes: 5, trials: 5, note: "6 graph layers"}
  - {model: model-ii, successes: 1, trials: 5, note: "pinched, no power grasp within 2 cm"}
  - {model: model-iii, successes: 0, trials: 5, note: "motions like Model II"}
  - {model: model-iv, successes: 0, trials: 5, note: "never pinched: height error 5 cm (sd 0), orientation 0 deg (sd 0)"}

# Table II: Model I on the 16 untrained objects, 5 trials each. The cells as printed sum to
# 58/80; the paper's total says 59/80 (73.75 %, and 73.85 % in the text).
table_2:
  - {object: plastic_beaker, paper_name: Plastic beaker, successes: 5, trials: 5}
  - {object: pet_bottle_soft, paper_name: PET bottle (soft), successes: 3, trials: 5}
  - {object: paper_scroll, paper_name: Paper scroll, successes: 3, trials: 5}
  - {object: sponge_large, paper_name: Sponge, successes: 4, trials: 5}
  - {object: water_bottle, paper_name: Water bottle, successes: 3, trials: 5}
  - {object: stuffed_dice_toy, paper_name: Stuffed dice toy, successes: 4, trials: 5}
  - {object: stuffed_football_toy, paper_name: Stuffed foot ball toy, successes: 4, trials: 5}
  - {object: stuffed_hamster_toy, paper_name: Stuffed hamster toy, successes: 3, trials: 5}
  - {object: canned_drink, paper_name: Canned drink, successes: 4, trials: 5}
  - {object: pet_bottle_hard, paper_name: PET bottle (hard), successes: 4, trials: 5}
  - {object: cup_noodle, paper_name: Cup noodle, successes: 4, trials: 5}
  - {object: polystyrene_case, paper_name: Polystyrene case, successes: 3, trials: 5}
  - {object: snack_package, paper_name: Snack package, successes: 5, trials: 5}
  - {object: cleaning_brush_case, paper_name: Cleaning brush case, successes: 3, trials: 5}
  - {object: cork_block, paper_name: Cork block, successes: 3, trials: 5}
  - {object: bottle_case, paper_name: Bottle case, successes: 3, trials: 5}
table_2_total: {successes: 59, trials: 80}

# What the paper reports without a number.
claims:
  labels: "Fig. 8: the total grasp force on the plastic tube was always higher with the wrong labels (heavy, hard, slippery) than with the correct ones; Fig. 9: with the wrong labels the tube was crushed into an oval, with the correct ones it stayed round; Model I trained without labels never succeeded"
  disturbance: "Sec. V-D: after an experimenter pulled the held object down or sideways, the hand recovered and reached the final grasping posture (no trial count or force given)"
  features: "Fig. 10: PCA of the last graph layer's node features at the final posture forms clusters per finger and per segment, the palm below all fingers; no clusters before training"
  safety: "no safety filter in the paper: the property labels alone set the grasp force"
