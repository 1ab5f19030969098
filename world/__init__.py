"""The world: unicycle kinematics of every robot and their on-board sensors."""
