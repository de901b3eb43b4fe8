#pragma once
// Everything of the engine in one include, for models, tests and tools.
#include "core/autograd.h"
#include "core/dtype.h"
#include "core/error.h"
#include "core/ops/elementwise.h"
#include "core/ops/linalg.h"
#include "core/ops/reduce.h"
#include "core/ops/view.h"
#include "core/rng.h"
#include "core/tensor.h"
