mapserver_test(common_types_test SOURCES status_test.cc dynamic_probabilities_test.cc packed_probabilities_test.cc point_codec_test.cc
  LIBS mapserver_common PkgConfig::ZSTD)
