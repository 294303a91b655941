"""Diagnostic studies of a replication: what the method's parts do on this replica, apart from the
method itself (``eed/learning`` imports none of them).

| module | question |
|---|---|
| :mod:`eed.studies.diagnose` | how well do the learned models predict each state dimension out of sample? (``eed diagnose DIR``) |
| :mod:`eed.studies.sensitivity` | do the models respond to the controls as the replica does? (``--sensitivity``) |
| :mod:`eed.studies.falls` | how do the failed trials fail? (``--falls``) |
| :mod:`eed.studies.lookahead_check` | does an L14 run's kick model rank the kicks as the replica does? (``--lookahead``) |
| :mod:`eed.studies.oracle` | what could a perfect model add? (planning with the replica itself) |
| :mod:`eed.studies.kick_ceiling` | how predictable is the best DS kick from the state at all? |
| :mod:`eed.studies.datagen` | exploration data in every state formulation at once (model comparisons) |

Tutorial 10 (``tutorials/10_diagnosing_a_replication.py``) walks through them.
"""
