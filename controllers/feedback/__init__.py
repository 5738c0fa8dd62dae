"""Feedback laws evaluated at every sample: PID (Sec. IV-A), feedback linearization with
deadbeat (Sec. IV-B, Eqs. 6-11), its adaptive variant, and the feedforward of Eq. 1."""
