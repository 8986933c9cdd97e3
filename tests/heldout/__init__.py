"""Held-out test recordings: an independent generator of measured-like groan recordings.

Nothing here imports groanmeter's model, simulators, synth, effects or compare
code: the model (:mod:`.model`), its event-located DOP853 solver (:mod:`.solver`),
the driver's pedal (:mod:`.forcing`), the sensor paths (:mod:`.sensors`) and the
recording and set writer (:mod:`.generator`) are written from the paper's physics
so that groanmeter's calibration can be tested on recordings it was not tuned to.
See README.md in this folder.
"""
