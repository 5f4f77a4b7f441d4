"""The meter's model in the frequency domain: S (Eq 12), T (Eq 13-14), σ_Δφ (Eq 16), and what
vibration compensation leaves."""
