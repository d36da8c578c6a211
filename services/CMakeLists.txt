# services: the LCM daemon's parts (docs/daemon.md): message intake, inference,
# collection, the fine-tune worker, the model store, command authentication, health,
# and the AI-deck bridge.
nanotune_add_module(NAME services
  SOURCES aideck_bridge.cc collector.cc command_auth.cc cpx.cc crazyflie_odometry.cc daemon.cc finetune_worker.cc
          health_monitor.cc inference.cc message_intake.cc model_store.cc
          sample_assembler.cc
  PUBLIC_DEPS nanotune::train nanotune::data nanotune::geometry nanotune::nn nanotune::util
              nanotune::lcm_types nlohmann_json::nlohmann_json opencv_core
  PRIVATE_DEPS nanotune::quant OpenSSL::Crypto opencv_imgproc opencv_imgcodecs)
add_subdirectory(python)
install(FILES python/nanotune_client.py DESTINATION ${CMAKE_INSTALL_DATADIR}/nanotune/examples
        COMPONENT runtime)
