# Estimation on the robot's side (edge/).
mapserver_test(robot_estimator_test SOURCES robot_estimator_test.cc
  LIBS mapserver_edge mapserver_dynamics_estimators mapserver_readers)
