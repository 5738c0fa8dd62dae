"""Optimal control: the collocation shared by the open loop and MPC (:mod:`.transcription`),
its condensed Newton and real-time-iteration solvers (:mod:`.condensing`, :mod:`.rti`) and
the optimal open-loop controller of Sec. IV-C (:mod:`.olopt`)."""
