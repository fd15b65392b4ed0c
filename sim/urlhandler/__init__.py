"""pyserial URL handlers of the simulator (``blendwalksim://NAME``)."""
