# owned by the CNN work: CnnModel (OpenCV dnn) on the committed model (the training side's tests
# are in tests/training/).
set(_cnn_test_defs
  MAPSERVER_DEFAULT_MODEL_DIR="${MAPSERVER_MODEL_DIR}"
  MAPSERVER_DEFAULT_BIN_DIR="${CMAKE_BINARY_DIR}/bin")

mapserver_test(cnn_model_test SOURCES cnn_model_test.cc
  LIBS mapserver_dynamics_cnn mapserver_cnn_dataset mapserver_readers nlohmann_json::nlohmann_json)
target_compile_definitions(cnn_model_test PRIVATE ${_cnn_test_defs})

mapserver_test(cnn_output_tail_test SOURCES cnn_output_tail_test.cc LIBS mapserver_dynamics_cnn)
