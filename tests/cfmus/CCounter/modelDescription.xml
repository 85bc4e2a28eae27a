<?xml version="1.0" encoding="UTF-8"?>
<fmiModelDescription
  fmiVersion="2.0"
  modelName="CCounter"
  guid="{8d3e5b71-2c64-4f0a-b9d8-61e0a7c4f2b9}"
  description="A counter with Integer and Boolean ports, in plain C"
  generationTool="tests/cfmus/cbuild.py"
  variableNamingConvention="flat"
  numberOfEventIndicators="0">

  <CoSimulation
    modelIdentifier="CCounter"
    canHandleVariableCommunicationStepSize="true"
    canGetAndSetFMUstate="false"
    canSerializeFMUstate="false"
    providesDirectionalDerivative="false">
    <SourceFiles>
      <File name="counter_fmi2.c"/>
      <File name="fmi2_common.c"/>
    </SourceFiles>
  </CoSimulation>

  <LogCategories>
    <Category name="logStatusError" description="Errors: illegal calls, unknown value references"/>
  </LogCategories>

  <DefaultExperiment startTime="0.0" stopTime="1.0" stepSize="0.001"/>

  <!-- ScalarVariable index (1-based, used by ModelStructure):
       1 increment, 2 count, 3 enable, 4 odd, 5 level -->
  <ModelVariables>
    <ScalarVariable name="increment" valueReference="0" causality="input" variability="discrete" description="Added to count at each step while enable is true">
      <Integer start="1"/>
    </ScalarVariable>
    <ScalarVariable name="count" valueReference="1" causality="output" variability="discrete" initial="exact" description="The count">
      <Integer start="0"/>
    </ScalarVariable>
    <ScalarVariable name="enable" valueReference="0" causality="input" variability="discrete" description="Whether a step counts">
      <Boolean start="true"/>
    </ScalarVariable>
    <ScalarVariable name="odd" valueReference="1" causality="output" variability="discrete" initial="calculated" description="Whether count is odd">
      <Boolean/>
    </ScalarVariable>
    <ScalarVariable name="level" valueReference="0" causality="output" variability="discrete" initial="calculated" description="count / 2">
      <Real/>
    </ScalarVariable>
  </ModelVariables>

  <ModelStructure>
    <Outputs>
      <Unknown index="2" dependencies=""/>
      <Unknown index="4" dependencies=""/>
      <Unknown index="5" dependencies=""/>
    </Outputs>
    <InitialUnknowns>
      <Unknown index="4" dependencies="2"/>
      <Unknown index="5" dependencies="2"/>
    </InitialUnknowns>
  </ModelStructure>

</fmiModelDescription>
