<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="CGain"
  guid="{c4f1a8e2-5d37-4b69-8e0a-7b2d9f6c1e53}"
  description="Static gain y = k u + c with direct feedthrough, in plain C"
  generationTool="tests/cfmus/cbuild.py"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="CGain"
    canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="false"
    canSerializeFMUstate="false"
    providesDirectionalDerivative="false">
    <SourceFiles>
      <File name="gain_fmi2.c"/>
      <File name="fmi2_common.c"/>
    </SourceFiles>
  </CoSimulation>

  <LogCategories>
    <Category name="logStatusError" description="Errors: illegal calls, unknown value references"/>
  </LogCategories>

  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="0.001"/>

  <!-- ScalarVariable index (1-based, used by ModelStructure) = valueReference + 1:
       1 k, 2 c, 3 u, 4 y -->
  <ModelVariables>
    <ScalarVariable name="k" valueReference="0" causality="parameter" variability="fixed" description="Gain">
      <Real start="1.0"/>
    </ScalarVariable>
    <ScalarVariable name="c" valueReference="1" causality="parameter" variability="fixed" description="Offset">
      <Real start="0.0"/>
    </ScalarVariable>
    <ScalarVariable name="u" valueReference="2" causality="input" variability="continuous" description="Input">
      <Real start="0.0"/>
    </ScalarVariable>
    <ScalarVariable name="y" valueReference="3" causality="output" variability="continuous" initial="calculated" description="Output, k u + c">
      <Real/>
    </ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <!-- y depends on u without a step: direct feedthrough. -->
    <Outputs>
      <Unknown index="4" dependencies="3" dependenciesKind="fixed"/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="4" dependencies="1 2 3"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
