# owned by the forest work: features and point classifiers (the training tool's smoke test is in
# tests/training/).
mapserver_test(features_test SOURCES features_test.cc LIBS mapserver_dynamics_forest mapserver_readers)
mapserver_test(point_classifier_test SOURCES point_classifier_test.cc LIBS mapserver_dynamics_forest)
target_compile_definitions(point_classifier_test PRIVATE MAPSERVER_MODEL_DIR="${MAPSERVER_MODEL_DIR}")
