# quant: the integer-only GAP8 trainer and its float side (docs/quant.md).
# nanotune_quant_int: integer arithmetic only (test/quant/no_float_test.cc disassembles
# it and fails on any floating-point instruction): kernels, losses, optimizers, the
# training step, the batches and their augmentation, the learning-rate set-up. nanotune_quant: the quantizer, the model file, the fine-tune driver.
nanotune_add_module(NAME quant_int DIR ${CMAKE_CURRENT_SOURCE_DIR}/int
  SOURCES augment.cc batch.cc ieee.cc int_model.cc int_trainer.cc kernels.cc kernels_avx2.cc kernels_avx512.cc
          learning_rates.cc losses.cc optimizer.cc trig.cc
  PUBLIC_DEPS nanotune::nn nanotune::util
  PRIVATE_DEPS OpenMP::OpenMP_CXX)
# Each level's kernels carry their own flags, selected at run time (core/util/cpu_isa.h).
nanotune_isa_sources(AVX512 ${CMAKE_CURRENT_SOURCE_DIR}/int/kernels_avx512.cc
                     AVX2 ${CMAKE_CURRENT_SOURCE_DIR}/int/kernels_avx2.cc)

nanotune_add_module(NAME quant
  SOURCES int_bench.cc int_finetune.cc int_model_file.cc quantizer.cc
  PUBLIC_DEPS nanotune::quant_int nanotune::train nanotune::data nanotune::nn nanotune::util
  PRIVATE_DEPS ZLIB::ZLIB)
