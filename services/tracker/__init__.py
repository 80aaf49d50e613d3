"""The tracker service: poses in, one intent estimate per HMM step out."""
