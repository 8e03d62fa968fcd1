//! Depth-to-point-cloud reprojection between equirectangular panoramas (Pathdreamer geometry, any heading).
