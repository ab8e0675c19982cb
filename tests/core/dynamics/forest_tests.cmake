# owned by the forest work: features, point classifiers, the training tool's smoke test.
mapserver_test(features_test SOURCES features_test.cc LIBS mapserver_dynamics_forest mapserver_readers)
mapserver_test(point_classifier_test SOURCES point_classifier_test.cc LIBS mapserver_dynamics_forest)
target_compile_definitions(point_classifier_test PRIVATE MAPSERVER_MODEL_DIR="${MAPSERVER_MODEL_DIR}")
# Runs build/bin/train_dynamics_forest on 2 real scans into a temp dir and loads its output.
mapserver_test(train_dynamics_forest_smoke_test SOURCES train_dynamics_forest_smoke_test.cc
  LIBS mapserver_dynamics_forest)
target_compile_definitions(train_dynamics_forest_smoke_test PRIVATE
  MAPSERVER_DEFAULT_BIN_DIR="${CMAKE_BINARY_DIR}/bin")
add_dependencies(train_dynamics_forest_smoke_test train_dynamics_forest)
