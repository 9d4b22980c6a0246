"""Real-time rendering: GL helpers, the camera, the render modes and the renderer that drives them."""
