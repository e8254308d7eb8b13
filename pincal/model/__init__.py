"""The robot and its sensor as a model: the chain's kinematics (the only Pinocchio), the mount's
placements, the camera, named parameters, and the predicted observations with their analytic
Jacobians."""
