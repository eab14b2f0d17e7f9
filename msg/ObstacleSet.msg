# The obstacles of the robot's scene (issue 21), in the convention of MoveIt's CollisionObject:
# solid primitives and triangle meshes, each with a pose. Published latched (transient_local) on
# `obstacles`; planner_node plans every request around the latest set it received, sim_node
# reports its clearance while executing. Lengths in metres.

# frame_id: the planner's base frame (every pose is given in it); stamp: time of the scene.
std_msgs/Header header

# shape_msgs/SolidPrimitive types taken: BOX (dimensions [x, y, z], full edge lengths), SPHERE
# ([radius]), CYLINDER ([height, radius], axis the pose's z axis) and CAPSULE below: a cylinder
# with hemispherical ends, dimensions as a cylinder's ([height of the cylindrical part, radius]).
# Any other type (CONE, PRISM, ...) makes the set invalid.
uint8 CAPSULE=101
shape_msgs/SolidPrimitive[] primitives
# The pose of each primitive (same length as primitives): its centre and orientation.
geometry_msgs/Pose[] primitive_poses

# Triangle meshes (at least one triangle each; a closed mesh bounds a solid, an open one is a
# surface) with the pose of each mesh's frame (same length as meshes).
shape_msgs/Mesh[] meshes
geometry_msgs/Pose[] mesh_poses
