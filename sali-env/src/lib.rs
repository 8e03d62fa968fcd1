//! Discrete VLN simulator and a procedural Matterport-format world (houses, renderer, episodes, writer).
