"""Estimators and controllers (PID, Kalman filter, MHE, MPC): issue 4. Imports stewart_model."""
