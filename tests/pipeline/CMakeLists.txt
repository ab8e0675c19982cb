mapserver_test(pipeline_test SOURCES ingest_frame_test.cc robot_pipeline_test.cc
  LIBS mapserver_pipeline mapserver_readers)
