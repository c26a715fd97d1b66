"""The paper's robustness study on the batch simulator (ROS-free): perturbations, analysis, figures, CLI."""
