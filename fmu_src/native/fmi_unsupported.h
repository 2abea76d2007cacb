/* fmi_unsupported.h: the one list of the FMI functions that no model of the project has.
 *
 * Included by fmi2_functions.c with FMI2_UNSUPPORTED(name, parameters) defined and by
 * fmi3_functions.c with FMI3_UNSUPPORTED(name, parameters): each entry becomes the exported
 * function fmi2<name> / fmi3<name>, which logs "<function> is not supported by this FMU" and
 * returns an error. The first parameter is always `instance`.
 */

#ifdef FMI2_UNSUPPORTED
FMI2_UNSUPPORTED(GetDirectionalDerivative, (fmi2Component instance, const fmi2ValueReference vUnknown_ref[],
                                            size_t nUnknown, const fmi2ValueReference vKnown_ref[], size_t nKnown,
                                            const fmi2Real dvKnown[], fmi2Real dvUnknown[]))
FMI2_UNSUPPORTED(CancelStep, (fmi2Component instance))
#endif

#ifdef FMI3_UNSUPPORTED
#define FMI3_GET(Type) (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, \
                        Type values[], size_t nValues)
#define FMI3_SET(Type) (fmi3Instance instance, const fmi3ValueReference valueReferences[], size_t nValueReferences, \
                        const Type values[], size_t nValues)
FMI3_UNSUPPORTED(GetFloat32, FMI3_GET(fmi3Float32))
FMI3_UNSUPPORTED(GetInt8, FMI3_GET(fmi3Int8))
FMI3_UNSUPPORTED(GetUInt8, FMI3_GET(fmi3UInt8))
FMI3_UNSUPPORTED(GetInt16, FMI3_GET(fmi3Int16))
FMI3_UNSUPPORTED(GetUInt16, FMI3_GET(fmi3UInt16))
FMI3_UNSUPPORTED(GetUInt32, FMI3_GET(fmi3UInt32))
FMI3_UNSUPPORTED(SetFloat32, FMI3_SET(fmi3Float32))
FMI3_UNSUPPORTED(SetInt8, FMI3_SET(fmi3Int8))
FMI3_UNSUPPORTED(SetUInt8, FMI3_SET(fmi3UInt8))
FMI3_UNSUPPORTED(SetInt16, FMI3_SET(fmi3Int16))
FMI3_UNSUPPORTED(SetUInt16, FMI3_SET(fmi3UInt16))
FMI3_UNSUPPORTED(SetUInt32, FMI3_SET(fmi3UInt32))
FMI3_UNSUPPORTED(GetBinary, (fmi3Instance instance, const fmi3ValueReference valueReferences[],
                             size_t nValueReferences, size_t valueSizes[], fmi3Binary values[], size_t nValues))
FMI3_UNSUPPORTED(SetBinary, (fmi3Instance instance, const fmi3ValueReference valueReferences[],
                             size_t nValueReferences, const size_t valueSizes[], const fmi3Binary values[],
                             size_t nValues))
FMI3_UNSUPPORTED(GetClock, (fmi3Instance instance, const fmi3ValueReference valueReferences[],
                            size_t nValueReferences, fmi3Clock values[]))
FMI3_UNSUPPORTED(SetClock, (fmi3Instance instance, const fmi3ValueReference valueReferences[],
                            size_t nValueReferences, const fmi3Clock values[]))
FMI3_UNSUPPORTED(GetNumberOfVariableDependencies, (fmi3Instance instance, fmi3ValueReference valueReference,
                                                   size_t *nDependencies))
FMI3_UNSUPPORTED(GetVariableDependencies, (fmi3Instance instance, fmi3ValueReference dependent,
                                           size_t elementIndicesOfDependent[], fmi3ValueReference independents[],
                                           size_t elementIndicesOfIndependents[],
                                           fmi3DependencyKind dependencyKinds[], size_t nDependencies))
FMI3_UNSUPPORTED(GetDirectionalDerivative, (fmi3Instance instance, const fmi3ValueReference unknowns[],
                                            size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                            const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                            size_t nSensitivity))
FMI3_UNSUPPORTED(GetAdjointDerivative, (fmi3Instance instance, const fmi3ValueReference unknowns[],
                                        size_t nUnknowns, const fmi3ValueReference knowns[], size_t nKnowns,
                                        const fmi3Float64 seed[], size_t nSeed, fmi3Float64 sensitivity[],
                                        size_t nSensitivity))
FMI3_UNSUPPORTED(EnterConfigurationMode, (fmi3Instance instance))
FMI3_UNSUPPORTED(ExitConfigurationMode, (fmi3Instance instance))
FMI3_UNSUPPORTED(GetIntervalDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                      size_t nValueReferences, fmi3Float64 intervals[],
                                      fmi3IntervalQualifier qualifiers[]))
FMI3_UNSUPPORTED(GetIntervalFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                       size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[],
                                       fmi3IntervalQualifier qualifiers[]))
FMI3_UNSUPPORTED(GetShiftDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, fmi3Float64 shifts[]))
FMI3_UNSUPPORTED(GetShiftFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, fmi3UInt64 counters[], fmi3UInt64 resolutions[]))
FMI3_UNSUPPORTED(SetIntervalDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                      size_t nValueReferences, const fmi3Float64 intervals[]))
FMI3_UNSUPPORTED(SetIntervalFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                       size_t nValueReferences, const fmi3UInt64 counters[],
                                       const fmi3UInt64 resolutions[]))
FMI3_UNSUPPORTED(SetShiftDecimal, (fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                   size_t nValueReferences, const fmi3Float64 shifts[]))
FMI3_UNSUPPORTED(SetShiftFraction, (fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                    size_t nValueReferences, const fmi3UInt64 counters[],
                                    const fmi3UInt64 resolutions[]))
FMI3_UNSUPPORTED(EvaluateDiscreteStates, (fmi3Instance instance))
FMI3_UNSUPPORTED(GetOutputDerivatives, (fmi3Instance instance, const fmi3ValueReference valueReferences[],
                                        size_t nValueReferences, const fmi3Int32 orders[], fmi3Float64 values[],
                                        size_t nValues))
FMI3_UNSUPPORTED(ActivateModelPartition, (fmi3Instance instance, fmi3ValueReference clockReference,
                                          fmi3Float64 activationTime))
FMI3_UNSUPPORTED(EnterStepMode, (fmi3Instance instance))
#undef FMI3_GET
#undef FMI3_SET
#endif
