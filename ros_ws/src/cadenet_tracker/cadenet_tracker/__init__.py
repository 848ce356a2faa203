"""The Kalman temporal tracker (KTT)."""
